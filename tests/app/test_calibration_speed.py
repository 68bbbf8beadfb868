"""The calibration drive's speed holds two speeds in turn, the changes ramped
(``robot_app.calibration_speed``)."""

from __future__ import annotations

import pytest

from drivers.errors import ConfigError
from robot_app.calibration_speed import HOLD_S, CalibrationSpeed
from robot_app.config import config_from_dict
from robot_app.ramp import SpeedRamp
from robot_app.records import Command


def _drive(speed: float, swing: float, accel: float, seconds: float, dt: float = 0.05):
    cycle, ramp = CalibrationSpeed(speed, swing), SpeedRamp(accel)
    sent, out = 0.0, []
    for k in range(int(seconds / dt)):
        t = k * dt
        sent = ramp.apply(Command(cycle.target(t, sent), 0.0, "calibrating", ""), t).v_mps
        out.append(sent)
    return out


def test_it_holds_each_speed_and_ramps_between():
    v = _drive(0.05, 0.6, 0.1, 30.0)
    assert min(v[40:]) == pytest.approx(0.02) and max(v) == pytest.approx(0.08)
    # each speed is held HOLD_S (20 steps of 0.05 s) once reached, then left at 0.1 m/s^2
    runs, k = [], 40
    while k < len(v) - 1:
        j = k
        while j + 1 < len(v) and v[j + 1] == v[k]:
            j += 1
        if j > k:
            runs.append(j - k + 1)
        k = j + 1
    assert len(runs) > 4 and all(r in (20, 21) for r in runs[1:-1]), runs  # whole holds
    steps = [abs(b - a) for a, b in zip(v, v[1:], strict=False)]
    assert max(steps) <= 0.1 * 0.05 + 1e-12
    # the mean speed is the calibration's (the floor covered is the same)
    assert sum(v) / len(v) == pytest.approx(0.05, rel=0.1)


def test_swing_0_is_one_speed():
    v = _drive(0.05, 0.0, 0.1, 10.0)
    assert v[20:] == [pytest.approx(0.05)] * len(v[20:])


def test_without_a_ramp_it_still_alternates():
    v = _drive(0.05, 0.5, 0.0, 2 * HOLD_S + 0.5)
    assert set(round(x, 6) for x in v) == {0.025, 0.075}


@pytest.mark.parametrize("value", [-0.1, 0.95, "a"])
def test_a_bad_speed_swing_names_the_file_and_key(value):
    with pytest.raises(ConfigError) as e:
        config_from_dict({"calibration": {"speed_swing": value}}, where="robot.yaml")
    assert "robot.yaml" in str(e.value) and "calibration.speed_swing" in str(e.value)


def _speed_change_flags(seed: int, swing: float, seconds: float = 40.0) -> tuple[int, int, float]:
    """(flagged, frames) of the frames taken while the forward speed changed, after the
    calibration, on the simulated white paper (the floor where a pitch of 0.05 deg shows),
    and how far the calibration drove."""
    import dataclasses
    import tempfile
    from pathlib import Path

    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    root = Path(__file__).resolve().parents[2]
    cfg = load_sim_config(root / "configs/sim.yaml")
    cfg = cfg.replace(calibration=dataclasses.replace(cfg.calibration, speed_swing=swing))
    with tempfile.TemporaryDirectory() as tmp:
        s = run_sim(
            cfg,
            world_path=root / "configs/worlds/bench/open_white_paper.yaml",
            seed=seed,
            duration_s=seconds,
            log_dir=tmp,
            rays_per_zone=64,
            keep_decisions=True,
        )
    flagged = frames = 0
    last_v, cal_x = None, 0.0
    for d in s["_decisions"]:
        det = d.detections.get(d.sensor)
        v = d.command.v_mps
        if d.command.state == "calibrating" and d.pose is not None:
            cal_x = d.pose[0]
        if det is not None and d.command.state == "driving" and last_v is not None:
            if v > 0 and abs(v - last_v) > 1e-6:
                flagged += int(det.is_deviation)
                frames += 1
        last_v = v
    return flagged, frames, cal_x


@pytest.mark.slow
def test_with_the_swing_the_models_accept_the_pitch_of_speeding_up_and_braking():
    """White paper, seeds 0-2, 40 s: of the frames taken while the speed changed (after
    the calibration: from rest after each fit, slowing before the cruise fit), at most 15 %
    flagged in every seed with the default swing, and fewer over the three seeds than with
    ``speed_swing: 0`` (measured: 1/71, 0/71, 6/71 against 35/71, 14/71, 42/71 at 60 s).
    The frames of one drive are correlated, so the bound is per seed and loose; the
    calibration covers the same floor either way (its distance within 10 %)."""
    with_swing, without = [0, 0], [0, 0]
    for seed in (0, 1, 2):
        f, n, x_swing = _speed_change_flags(seed, 0.6)
        assert n >= 20 and f / n <= 0.15, (seed, f, n)
        with_swing = [with_swing[0] + f, with_swing[1] + n]
        f0, n0, x_flat = _speed_change_flags(seed, 0.0)
        without = [without[0] + f0, without[1] + n0]
        assert x_swing == pytest.approx(x_flat, rel=0.1, abs=0.02)
    assert with_swing[0] / with_swing[1] < without[0] / without[1], (with_swing, without)
