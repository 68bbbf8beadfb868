"""``--rerun SPEC``: where the live view goes. Parsing only; nothing of rerun is imported."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from drivers.errors import ConfigError

MODES = ("spawn", "connect", "save")
SPEC_HELP = "spawn | connect | connect=URL | save=PATH.rrd"


@dataclass(frozen=True)
class RerunSpec:
    """Where a ``RerunSink`` sends its recording.

    ``mode`` is ``"spawn"`` (start a local viewer), ``"connect"`` (a running viewer's gRPC
    endpoint: ``url``, or rerun's default ``rerun+http://127.0.0.1:9876/proxy`` when None)
    or ``"save"`` (an ``.rrd`` file at ``path``).
    """

    mode: str
    url: str | None = None
    path: Path | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"--rerun: mode must be one of {MODES}, got {self.mode!r}")
        if self.mode == "save" and self.path is None:
            raise ConfigError("--rerun save needs a file: save=PATH.rrd")

    def __str__(self) -> str:
        if self.mode == "save":
            return f"save={self.path}"
        if self.mode == "connect" and self.url:
            return f"connect={self.url}"
        return self.mode


def parse_rerun_spec(text: str) -> RerunSpec:
    """``spawn``, ``connect``, ``connect=URL`` or ``save=PATH`` -> ``RerunSpec``.

    Raises ``ConfigError`` naming the flag and what was wrong. ``save=PATH`` checks that
    the folder exists (the file is created when the sink opens).
    """
    if not isinstance(text, str):
        raise ConfigError(f"--rerun: expected {SPEC_HELP}, got {text!r}")
    raw = text.strip()
    if not raw:
        raise ConfigError(f"--rerun is empty: expected {SPEC_HELP}")
    mode, sep, value = raw.partition("=")
    mode = mode.strip().lower()
    value = value.strip()
    _one_view(text, value)
    if mode == "spawn" and not sep:
        return RerunSpec("spawn")
    if mode == "connect":
        if sep and not value:
            raise ConfigError("--rerun connect=: the URL is empty (or give plain 'connect')")
        if value and "://" not in value:
            raise ConfigError(
                f"--rerun connect={value}: not a URL; expected e.g. "
                "rerun+http://192.168.1.10:9876/proxy"
            )
        return RerunSpec("connect", url=value or None)
    if mode == "save":
        if not value:
            raise ConfigError("--rerun save needs a file: save=PATH.rrd")
        path = Path(value).expanduser()
        if path.is_dir():
            raise ConfigError(f"--rerun save={value}: is a folder; give a file name (.rrd)")
        if not path.parent.is_dir():
            raise ConfigError(f"--rerun save={value}: folder {path.parent} does not exist")
        return RerunSpec("save", path=path)
    raise ConfigError(f"--rerun {text!r}: expected {SPEC_HELP}")


def _one_view(text: str, value: str) -> None:
    """Refuse ``save=a.rrd,spawn`` and the like: one view per ``--rerun``, and a file
    name or URL that ends in a second mode is a typo, not a name."""
    for part in value.split(",")[1:]:
        if part.strip().partition("=")[0].strip().lower() in MODES:
            raise ConfigError(
                f"--rerun {text}: one view at a time ({SPEC_HELP}); "
                "'save=' and 'connect=' take one file or URL"
            )


def argparse_type(text: str) -> RerunSpec:
    """``parse_rerun_spec`` for ``argparse`` (``type=``): errors become usage errors."""
    import argparse

    try:
        return parse_rerun_spec(text)
    except ConfigError as err:
        raise argparse.ArgumentTypeError(str(err)) from err
