"""The live view in rerun: the one package that imports ``rerun`` (rerun-sdk 0.41).

``parse_rerun_spec(text) -> RerunSpec`` reads a ``--rerun`` flag value without importing
rerun; ``RerunSink(spec, *, app_id="robot-app", recording=None, ...)`` is a
``robot_app.records.SessionSink`` that draws the session (``robot_app.viz.sink``); the
layout is ``robot_app.viz.layout``; what it draws, as numpy, ``robot_app.viz.geometry``.
``import robot_app.viz`` stays cheap: rerun is imported when a sink is made.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from robot_app.viz.spec import SPEC_HELP, RerunSpec, argparse_type, parse_rerun_spec

if TYPE_CHECKING:
    from robot_app.viz.sink import RerunSink

__all__ = ["SPEC_HELP", "RerunSink", "RerunSpec", "argparse_type", "parse_rerun_spec"]


def __getattr__(name: str):
    if name == "RerunSink":
        from robot_app.viz.sink import RerunSink

        return RerunSink
    raise AttributeError(f"module 'robot_app.viz' has no attribute {name!r}")
