"""How far a run got: net displacement, area covered, share of time avoiding. Pure.

From a run's decisions: each one's pose (the simulator's true pose, else the base's
odometry, else the commanded velocities integrated over time) and state. ``distance_m``
elsewhere is path length, so back-and-forth counts as distance; these say whether the
robot went places:

- ``net_displacement_m``: from the first pose to the last;
- ``max_displacement_m``: the farthest any pose got from the first;
- ``area_cells``, ``area_m2``: the cells of ``cell_m`` (10 cm) the robot's centre visited;
- ``avoiding_share``: the share of driving time (states ``driving`` and ``avoiding``)
  spent ``avoiding``, each decision weighing the time until the next.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from typing import Any

CELL_M = 0.10


def integrate_commands(decisions: Sequence[Any]) -> list[tuple[float, float, float]]:
    """Poses from the commanded ``v``/``omega`` held between decisions (start at 0)."""
    x = y = th = 0.0
    out = []
    last = None
    for d in decisions:
        if last is not None:
            dt = max(0.0, d.t_s - last.t_s)
            v, w = last.command.v_mps, last.command.omega_radps
            v = 0.0 if v != v else v
            w = 0.0 if w != w else w
            mid = th + 0.5 * w * dt
            x, y, th = x + v * dt * math.cos(mid), y + v * dt * math.sin(mid), th + w * dt
        out.append((x, y, th))
        last = d
    return out


def path_of(decisions: Sequence[Any]) -> tuple[list[tuple[float, float, float]], str]:
    """The run's poses and where they come from (``pose``, ``odometry``, ``commands``)."""
    if decisions and all(d.pose is not None for d in decisions):
        return [tuple(d.pose) for d in decisions], "pose"
    odo = [d.odometry for d in decisions if d.odometry is not None]
    if odo and len(odo) == len(decisions):
        return [tuple(p) for p in odo], "odometry"
    return integrate_commands(decisions), "commands"


def progress(decisions: Sequence[Any], cell_m: float = CELL_M) -> dict[str, Any]:
    """The progress figures of a run (see the module docstring)."""
    path, source = path_of(decisions)
    out: dict[str, Any] = {
        "net_displacement_m": 0.0,
        "max_displacement_m": 0.0,
        "area_cells": 0,
        "area_m2": 0.0,
        "avoiding_share": 0.0,
        "progress_from": source,
    }
    if not path:
        return out
    x0, y0 = path[0][0], path[0][1]
    out["net_displacement_m"] = math.hypot(path[-1][0] - x0, path[-1][1] - y0)
    out["max_displacement_m"] = max(math.hypot(p[0] - x0, p[1] - y0) for p in path)
    cells = {(math.floor(p[0] / cell_m), math.floor(p[1] / cell_m)) for p in path}
    out["area_cells"] = len(cells)
    out["area_m2"] = len(cells) * cell_m * cell_m
    moving = avoiding = 0.0
    for a, b in itertools.pairwise(decisions):
        dt = max(0.0, b.t_s - a.t_s)
        if a.command.state in ("driving", "avoiding"):
            moving += dt
            if a.command.state == "avoiding":
                avoiding += dt
    out["avoiding_share"] = avoiding / moving if moving > 0 else 0.0
    return out


def format_progress(p: dict[str, Any]) -> str:
    """One line for the printed summary."""
    return (
        f"net displacement {p['net_displacement_m']:.2f} m (farthest "
        f"{p['max_displacement_m']:.2f} m), area covered {p['area_cells']} cells of 10 cm "
        f"({p['area_m2']:.2f} m2), avoiding {100 * p['avoiding_share']:.0f}% of the time "
        f"(from {p['progress_from']})"
    )


class ProgressSink:
    """A session sink that keeps what ``progress`` needs of each decision (its time,
    pose, odometry and command) and gives the summary's progress keys."""

    def __init__(self) -> None:
        self.decisions: list[Any] = []

    def decision(self, dec: Any) -> None:
        self.decisions.append(dec)

    def summary(self) -> dict[str, Any]:
        return progress(self.decisions)

    def __getattr__(self, name: str):  # the other sink methods
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None
