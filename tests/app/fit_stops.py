"""A check shared by the tests of the stops to fit a model."""

from __future__ import annotations

from robot_app.core import FIT_FROM_MPS


def assert_fits_start_near_rest(decisions) -> int:
    """Every fit (``fitting``) follows a command of at most ``core.FIT_FROM_MPS``: the
    robot slowed (ramped) first, so the stop does not pitch the mount; returns the fits."""
    fits = 0
    for before, d in zip(decisions, decisions[1:]):
        if d.command.state == "fitting" and before.command.state != "fitting":
            fits += 1
            assert before.command.v_mps <= FIT_FROM_MPS + 1e-9, (d.t_s, before.command)
    return fits
