"""Issue 21: faults the first fakes never made, on the robot's code path (real TMF8820
and Create 2 drivers against their pty fakes, real bytes).

Each test acts on what the robot does (the ``Watch`` sink: a fault starts once the robot
drives, the run ends once the expected thing happened), never on a timer; a run that
never reaches its condition ends at ``CAP_S`` and fails. Every fault path ends with the
wheels commanded to zero on the bytes the fake Create 2 received (where the link still
takes bytes), exit code 3, and a summary.json that says what happened.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from drivers.clock import ManualClock
from drivers.create2 import protocol as oi
from drivers.errors import SensorTimeout
from drivers.sensor import RangeSensor, SensorStats
from robot_app.logbook import read_events
from robot_app.robot_run import run_robot
from robot_app.runner import SensorNotice, ThreadedSource
from tests.app.test_robot_faults import CAP_S, NAMES, Rig, Watch, sim_frames, write_config


@pytest.fixture(scope="module")
def frames():
    return sim_frames()


@pytest.fixture
def rig(frames):
    r = Rig(frames)
    yield r
    r.close()


def summary_file(s):
    return json.loads((Path(s["log_dir"]) / "summary.json").read_text())


def last_drive(rig):
    drives = [args for _, op, args in rig.base.state.history if op == oi.DRIVE_DIRECT]
    return drives[-1] if drives else None


def stops_after(watch, kind):
    after = watch.since(kind) or []
    return after, all(d.command.v_mps == 0 and d.command.omega_radps == 0 for d in after)


# -- range sensors: frozen, flooding --------------------------------------------------------
@pytest.mark.parametrize("frozen", [("centre",), NAMES])
def test_a_sensor_repeating_its_last_frame_is_stale_and_stops_the_robot(rig, tmp_path, frozen):
    """Before: ~70 copies of one frame were fresh frames; the robot drove on."""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)

    def freeze(w):
        for n in frozen:
            rig.sensors[n].repeat_last()

    def thaw(w):
        for n in frozen:
            rig.sensors[n].resume()

    watch = Watch().when(lambda w: w.driving(), freeze)
    watch.when(lambda w: "stopped" in w.states, thaw)
    watch.stop_when(
        lambda w: (
            "stopped" in w.states
            and any(x in ("driving", "avoiding") for x in w.states[w.states.index("stopped") :])
        )
    )
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop)
    assert s["reason"] == "stop requested", s
    ev = read_events(Path(s["log_dir"]))
    why = next(e.message for e in ev if e.kind == "state" and e.data.get("new") == "stopped")
    # the first frozen sensor to go stale stops it (they freeze one after the other)
    assert "no frame for 0.6 s" in why and any(n in why for n in frozen), why
    said = [e for e in ev if e.kind == "stale"]
    for n in frozen:
        assert any(e.data["sensor"] == n and "repeats its last frame" in e.message for e in said)
        assert s["frames_dropped_by_reason"][n]["repeated"] > 0
        assert summary_file(s)["frames_dropped_by_reason"][n]["repeated"] > 0
    # every decision between the stop and the fresh frames again held the wheels
    states = [e for e in ev if e.kind == "state"]
    t_stop = next(e.t_s for e in states if e.data.get("new") == "stopped")
    t_go = next(e.t_s for e in states if e.t_s > t_stop and e.data.get("new") != "stopped")
    held = [d for d in watch.decisions if t_stop <= d.t_s < t_go]
    assert all(d.command.v_mps == 0 for d in held)
    assert rig.stopped()


def test_a_flooding_sensor_never_has_the_robot_act_on_old_frames(rig, tmp_path):
    """Before: a 100x flood filled the reader's queue and the loop acted on frames 1.5-2.4 s
    old (judged between frame stamps, never against the clock). Now the loop takes each
    sensor's freshest frame, and none older than sensor_timeout_s by the clock; the
    bound is the robot's own (an older frame is dropped), not this test's timing."""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)

    def flood(w):
        for f in rig.sensors.values():
            f.flood(100.0)

    watch = Watch().when(lambda w: w.driving(), flood)
    watch.stop_when(lambda w: w.driving(40))
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop)
    assert s["reason"] == "stop requested", s
    assert s["frame_age_s"]["max"] <= cfg.timeouts.sensor_timeout_s, s["frame_age_s"]
    by_reason = s["frames_dropped_by_reason"]
    assert sum(by_reason[n].get("superseded", 0) for n in NAMES) > 0, by_reason
    assert s["frames_dropped"] == {n: sum(by_reason[n].values()) for n in NAMES}
    assert rig.stopped()


# -- the source's rules on a manual clock (no threads' timing involved) -----------------
class GatedSensor(RangeSensor):
    """Frames from a list, one for each ``allow()``; timeouts meanwhile (a backend, not a
    mock: the reader thread calls it like any other)."""

    def __init__(self, name, frames):
        super().__init__(name)
        self._frames = list(frames)
        self._allowed = threading.Semaphore(0)

    def allow(self, n=1):
        for _ in range(n):
            self._allowed.release()

    @property
    def stats(self):
        return SensorStats()

    def _read_frame(self, timeout_s):
        if self._allowed.acquire(timeout=timeout_s):
            return self._frames.pop(0)
        raise SensorTimeout(f"{self.name}: none")


def until(predicate, limit_s=20.0):
    """Wait for a condition the reader thread brings about (the limit only ends a test
    that fails)."""
    done = threading.Event()
    for _ in range(int(limit_s / 0.005)):
        if predicate():
            return True
        done.wait(0.005)
    return predicate()


def stamped(frame, t_s):
    return frame.__class__(**{**frame.__dict__, "t_s": t_s})


def test_the_source_keeps_the_freshest_frame_and_refuses_old_ones(frames):
    clock = ManualClock(100.0)
    fs = [stamped(f, 100.0 + 0.01 * i) for i, f in enumerate(frames["centre"][:5])]
    late = stamped(frames["centre"][5], 100.5)
    sensor = GatedSensor("centre", [*fs, late])
    src = ThreadedSource([sensor], clock, max_age_s=1.0)
    try:
        sensor.allow(5)  # five frames before the loop takes any: a flood, a busy loop
        assert until(lambda: src.drops["centre"]["superseded"] == 4)
        assert src.next(5.0) is fs[-1]  # the freshest
        sensor.allow()
        assert until(lambda: len(src._items) == 1)
        clock.set(101.6)  # it waited 1.1 s by the clock before the loop came for it
        assert src.next(0.05) is None
        assert src.drops["centre"]["too old"] == 1
        assert src.dropped == {"centre": 5}
    finally:
        src.close()


def test_the_source_drops_repeats_and_says_so(frames):
    a, b = frames["left"][:2]
    copies = [stamped(a, 0.1 * i) for i in range(1, 4)]  # same result, systick, counts
    sensor = GatedSensor("left", [a, *copies, b])
    src = ThreadedSource([sensor], ManualClock(0.0))
    try:
        sensor.allow()
        assert src.next(5.0) is a
        sensor.allow()
        first = src.next(5.0)
        assert isinstance(first, SensorNotice) and first.kind == "repeating"
        assert "left: the sensor repeats its last frame" in first.message
        sensor.allow(2)
        assert until(lambda: src.drops["left"]["repeated"] == 3)
        assert src.next(0.05) is None  # repeats never reach the loop
        sensor.allow()
        again = src.next(5.0)
        assert isinstance(again, SensorNotice) and again.kind == "fresh"
        assert "after 3 repeated" in again.message
        assert src.next(5.0) is b
        assert src.drop_report()["left"] == {
            "repeated": 3,
            "superseded": 0,
            "too old": 0,
            "piled up while fitting": 0,
            "garbled": 0,
        }
    finally:
        src.close()


# -- the Create 2: a link that stops reading, a silent stream, a pulled cable --------------
def test_a_create2_that_stops_reading_ends_the_run_as_a_hardware_fault(rig, tmp_path):
    """Before: the write blocked forever holding the command lock; the watchdog could not
    run, the wheels stayed at speed and the run never ended. Now the write times out, the
    run ends (exit 3, summary), and once the link takes bytes again the stop gets through
    (the test gives it back when the fault is announced, before the runner's last stop)."""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    watch = Watch().when(lambda w: w.driving(5), lambda w: rig.base.stop_reading())
    watch.when(
        lambda w: any(e.kind == "fault" for e in w.events), lambda w: rig.base.resume_reading()
    )
    out = {}
    t = threading.Thread(
        target=lambda: out.update(s=run_robot(cfg, duration_s=CAP_S, sinks=[watch])),
        daemon=True,
    )
    t.start()
    t.join(CAP_S + 30.0)
    assert not t.is_alive(), "the run never ended on a Create 2 that stopped reading"
    s = out["s"]
    assert s["exit_code"] == 3 and s["reason"] == "hardware error", s
    assert rig.base.port in s["faults"][0] and "timed out" in s["faults"][0]
    assert summary_file(s)["reason"] == "hardware error"
    ev = read_events(Path(s["log_dir"]))
    assert any(e.kind == "fault" and rig.base.port in e.message for e in ev)
    assert rig.stopped() and last_drive(rig) == (0, 0)


def test_a_silent_create2_stream_is_a_fault_before_a_bump_goes_unseen(rig, tmp_path):
    """Before: the stream went silent, the bumper was pressed, the robot drove on. (It
    now waits, stopped, for the stream: tests/app/test_robot_base_stream.py; here the
    stream never comes back and the wait is short.)"""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)

    def silence(w):
        rig.base.silence_stream()
        rig.base.set_bump(True, False)  # pressed, but no frame says so any more

    watch = Watch().when(lambda w: w.driving(5), silence)
    watch.stop_when(lambda w: len(w.since("fault") or ()) > 0 or w.driving(2000))
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop, base_silent_wait_s=0.5)
    assert s["exit_code"] == 3 and s["reason"] == "hardware error", s
    assert "no sensor stream frame" in s["faults"][0] and rig.base.port in s["faults"][0]
    assert summary_file(s)["exit_code"] == 3
    assert rig.stopped() and last_drive(rig) == (0, 0)


def test_an_unplugged_create2_is_a_hardware_error_with_a_summary(rig, tmp_path, capsys):
    """Before: a raw termios.error escaped drive() and close(): "internal error", exit 1,
    no summary.json. Through the CLI, as a user runs it."""
    from robot_app.cli import main

    write_config(tmp_path, rig.sensors, rig.base.port)

    def unplug_when_moving():
        if rig.base.wait_for(lambda st: st.left_mmps != 0, CAP_S):
            rig.base.unplug()

    threading.Thread(target=unplug_when_moving, daemon=True).start()
    code = main(
        ["calibrate-then-drive", "--config", str(tmp_path / "robot.yaml"), "--duration", str(CAP_S)]
    )
    err = capsys.readouterr()
    assert code == 3, err
    assert "internal error" not in err.err
    (d,) = (tmp_path / "logs").glob("*-robot")
    summary = json.loads((d / "summary.json").read_text())
    assert summary["exit_code"] == 3 and summary["reason"] == "hardware error"
    assert rig.base.port in summary["faults"][0]
    assert f"fault: Create 2 on {rig.base.port}" in err.out, err.out


# -- sim --serial: why frames were dropped ---------------------------------------------------
@pytest.mark.slow  # a real-time run: ~15 s on the 2-core VM
def test_sim_serial_says_why_frames_were_dropped(tmp_path):
    """Profiled (tests/benchmarks/bench_serial_sim.py): nearly all of sim --serial's
    drops are the frames that came while the models were fitted (the loop is in the fit
    for seconds; the robot stands). The summary now says so, per sensor and reason."""
    from robot_app.config import load_config
    from robot_app.runner import DROP_REASONS
    from robot_app.serial_sim import run_sim_serial
    from tests.app.test_robot_faults import ROOT

    cfg = load_config(ROOT / "configs/sim.yaml")
    s = run_sim_serial(
        cfg,
        world_path=ROOT / "configs/worlds/default.yaml",
        seed=0,
        duration_s=8.0,
        log_dir=str(tmp_path),
        rays_per_zone=16,
    )
    by_reason = s["frames_dropped_by_reason"]
    assert set(by_reason) == set(s["frames"])
    for name, reasons in by_reason.items():
        assert set(reasons) <= set(DROP_REASONS)
        assert s["frames_dropped"][name] == sum(reasons.values())
    assert summary_file(s)["frames_dropped_by_reason"] == by_reason
