"""The calibration drive weaves (``robot_app.calibration_weave``): its heading follows a
sine of the distance driven, a stop does not turn it, 0 drives straight; and in a
simulated calibration the robot's true heading does so too, after a straight start, and
until a frame is not a plane where the start's floor is (the guard)."""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import ConfigError
from robot_app.calibration_weave import MAX_RADPS, WAVELENGTH_M, CalibrationWeave
from robot_app.config import config_from_dict

ROOT = Path(__file__).resolve().parents[2]


def _drive(weave_deg, speeds, dt=0.05):
    """Commands applied exactly (a perfect base): (s, heading) after each step."""
    w = CalibrationWeave(weave_deg)
    w.begin()
    s = th = 0.0
    out = []
    for k, v in enumerate(speeds):
        omega = w.turn(v)
        assert abs(omega) <= MAX_RADPS + 1e-12
        w.note(v, omega, k * dt)
        s, th = s + v * dt, th + omega * dt
        out.append((s, th))
    return out


@pytest.mark.parametrize("speed", [0.02, 0.05, 0.08])
def test_the_heading_follows_the_weave_of_the_distance(speed):
    amp = math.radians(20.0)
    path = _drive(20.0, [speed] * int(3 * WAVELENGTH_M / speed / 0.05))
    s, th = np.array(path).T
    goal = amp * np.sin(2 * np.pi * s / WAVELENGTH_M)
    # after the first tenth of a wavelength it follows within 3 deg (the pull corrects the
    # one-step lag of the commands)
    late = s > 0.1 * WAVELENGTH_M
    assert np.max(np.abs(th[late] - goal[late])) < math.radians(3.0)
    assert np.max(th) == pytest.approx(amp, abs=math.radians(3.0))
    assert np.min(th) == pytest.approx(-amp, abs=math.radians(3.0))
    # over whole wavelengths the mean heading is the start's
    whole = s <= 2 * WAVELENGTH_M
    assert abs(np.mean(th[whole])) < math.radians(2.0)


def test_a_stop_neither_turns_it_nor_moves_the_weave_on():
    speeds = [0.05] * 30 + [0.0] * 40 + [0.05] * 30
    path = _drive(20.0, speeds)
    s, th = np.array(path).T
    assert np.all(s[30:70] == s[29]) and np.all(th[30:70] == th[29])


def test_weave_0_drives_straight():
    path = _drive(0.0, [0.05] * 200)
    assert all(th == 0.0 for _, th in path)


def test_it_drives_straight_until_it_begins_and_after_it_stops_it_returns_to_the_start_heading():
    w = CalibrationWeave(20.0)
    dt, th, k = 0.05, 0.0, 0
    for _ in range(100):  # not begun: straight
        assert w.turn(0.05) == 0.0
        w.note(0.05, 0.0, k * dt)
        k += 1
    w.begin()
    s0 = w.s_m
    for _ in range(30):  # a quarter wavelength: it turns to the amplitude
        om = w.turn(0.05)
        w.note(0.05, om, k * dt)
        th, k = th + om * dt, k + 1
    assert th > math.radians(10) and w.s_m > s0
    w.stop()
    w.begin()  # once stopped, it does not begin again
    assert not w.weaving
    for _ in range(200):
        om = w.turn(0.05)
        w.note(0.05, om, k * dt)
        th, k = th + om * dt, k + 1
    assert abs(th) < math.radians(0.5)


@pytest.mark.parametrize("value", [-1, 46, "a"])
def test_a_bad_weave_names_the_file_and_key(value):
    with pytest.raises(ConfigError) as e:
        config_from_dict({"calibration": {"weave_deg": value}}, where="robot.yaml")
    assert "robot.yaml" in str(e.value) and "calibration.weave_deg" in str(e.value)


def _run(weave_deg: float, duration_s: float, world: str, seed: int = 0):
    """A simulated drive: its decisions and events."""
    import dataclasses

    from robot_app.commands.common import load_sim_config
    from robot_app.logbook import read_events
    from robot_app.sim_run import run_sim

    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    cfg = cfg.replace(calibration=dataclasses.replace(cfg.calibration, weave_deg=weave_deg))
    with tempfile.TemporaryDirectory() as tmp:
        s = run_sim(cfg, world_path=ROOT / world, seed=seed, duration_s=duration_s,
                    log_dir=tmp, rays_per_zone=16, keep_decisions=True)
        events = read_events(next(Path(tmp).iterdir()))
    return s["_decisions"], events


def _headings(weave_deg: float, duration_s: float = 14.0, state: str = "calibrating", seed=0):
    """The true headings of the decisions in ``state`` of a simulated drive on open wood
    (the calibration drive: 14 s)."""
    decisions, events = _run(weave_deg, duration_s, "configs/worlds/bench/open_wood.yaml", seed)
    assert not [e for e in events if e.data.get("weave") is False]  # the guard kept quiet
    assert len([e for e in events if e.data.get("weave") is True]) == (weave_deg > 0)
    return [d.pose[2] for d in decisions if d.command.state == state]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_wall_in_the_weaves_wider_view_stops_it_and_that_frame_is_left_out(seed):
    """In the corridor (walls 0.6 m either side) the straight start does not see the
    walls, the weave's wider view does: before, its frames went into the models, which
    then missed the corridor's bottle cap (7 of 7 seeds); now the first such frame stops
    the weave and the drive goes on straight."""
    from robot_app.config import CalibrationConfig

    default = CalibrationConfig().weave_deg
    assert default > 0  # the default weaves
    decisions, events = _run(default, 14.0, "configs/worlds/corridor.yaml", seed)
    stopped = [e for e in events if e.data.get("weave") is False]
    assert len(stopped) == 1, [e.message for e in events]
    assert "while weaving" in stopped[0].message and "zone" in stopped[0].message
    cal = [d for d in decisions if d.command.state == "calibrating"]
    before = [d.pose[2] for d in cal if d.t_s < stopped[0].t_s]
    late = [d.pose[2] for d in cal if d.t_s > stopped[0].t_s + 4.0]
    assert before and late
    # straight again, back near the start's heading (the weave counts the commands sent;
    # the simulated base's true heading drifts from them by a few degrees)
    assert max(late) - min(late) < math.radians(1.0)
    assert max(abs(h) for h in late) < math.radians(6.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_simulated_calibration_drive_weaves_within_its_amplitude(seed):
    th = np.array(_headings(20.0, seed=seed))
    assert th.size > 60
    assert np.max(th) > math.radians(15) and np.min(th) < -math.radians(15)
    assert np.max(np.abs(th)) < math.radians(25)
    assert np.all(np.array(_headings(0.0, seed=seed)) == 0.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_after_the_weave_the_robot_goes_on_along_the_start_heading(seed):
    """The weave ends where it ends (up to 20 deg off); driving, the robot steers back
    to the heading it started calibrating with (the policy's preferred heading)."""
    th = np.array(_headings(20.0, duration_s=40.0, state="driving", seed=seed))
    assert th.size > 40
    assert abs(th[-1]) < math.radians(2.0), math.degrees(th[-1])


@pytest.mark.slow
def test_on_wood_the_weaved_models_know_the_floor_off_their_line():
    """Simulated wood (planks along the drive): models fitted on a straight drive flag most
    of a side sensor's frames at other places of the same floor; weaved, few, at the
    calibration's heading and the opposite one, over three seeds
    (``tests/benchmarks/bench_floor_cover.py``)."""
    from tests.benchmarks.bench_floor_cover import run_one

    worst = {}
    for label, sets in (("straight", [("calibration.weave_deg", 0)]), ("weave", [("calibration.weave_deg", 20)])):
        for seed in range(3):
            rates = run_one((label, sets, "wood", seed, 20, 64))["rates"]
            for case in ("+0", "+180"):
                worst[(label, seed, case)] = max(rates[case].values())
    for seed in range(3):
        for case in ("+0", "+180"):
            assert worst[("weave", seed, case)] <= 0.2, worst
    straight = np.mean([v for k, v in worst.items() if k[0] == "straight"])
    weave = np.mean([v for k, v in worst.items() if k[0] == "weave"])
    assert weave < straight - 0.3, worst


def test_a_command_counts_for_at_most_the_bases_deadline_and_time_never_goes_back():
    from robot_app.calibration_weave import MAX_GAP_S

    w = CalibrationWeave(20.0)
    w.note(0.05, 0.5, 0.0)
    w.note(0.05, 0.5, 5.0)  # 5 s without a command: the base stopped after MAX_GAP_S
    assert w.s_m == pytest.approx(0.05 * MAX_GAP_S) and w.heading == pytest.approx(0.5 * MAX_GAP_S)
    w.note(0.05, 0.5, 4.9)  # earlier than the last: nothing, and the next gap counts from 5.0
    assert w.s_m == pytest.approx(0.05 * MAX_GAP_S)
    w.note(0.05, 0.5, 5.1)
    assert w.s_m == pytest.approx(0.05 * (MAX_GAP_S + 0.1))
    w.replace_last(0.0, 0.0)  # held at zero by the runner
    w.note(0.0, 0.0, 5.2)
    assert w.s_m == pytest.approx(0.05 * (MAX_GAP_S + 0.1))


def test_a_stop_sent_at_a_wakeup_changes_nothing_that_a_replay_would_not_see():
    """Replay gives the core the frames, not the runner's wakeups: a stale stop sent by
    ``Core.tick`` while every sensor was quiet must not change the weave's later
    commands (before: it did, and ``replay --check`` would have differed)."""
    import dataclasses

    from tests.app.test_runner_wait import NAMES, _core, _frame

    def run(with_tick: bool):
        core = _core(timeout_s=0.2)  # a stop sent within the weave's MAX_GAP_S
        core.cfg = core.cfg.replace(
            calibration=dataclasses.replace(core.cfg.calibration, weave_deg=20.0)
        )
        core._cal_weave = CalibrationWeave(20.0)
        out, t = [], 1.0
        for k in range(40):
            if k == 20:  # every sensor quiet for 2 s
                if with_tick:
                    # 0.1 s after the last frame: the oldest (left, 0.27 s) is stale
                    assert core.tick(t - 0.083 + 0.1) is not None
                t += 2.0
            _, cmd = core.on_frame(_frame(NAMES[k % 3], t, k))
            out.append((round(cmd.v_mps, 12), round(cmd.omega_radps, 12), cmd.state))
            t += 0.083
        return out

    live, replayed = run(True), run(False)
    assert any(w != 0.0 for _, w, _ in live)
    assert live == replayed
