"""Moved to ``drivers.schema`` (below both its users); kept for ``robot_app/config.py``."""

from drivers.schema import Reader, load_yaml, parse_yaml

__all__ = ["Reader", "load_yaml", "parse_yaml"]
