"""Issue 21's leftover: the Create 2's sensor stream goes silent (bumpers and cliff
sensors unseen). The robot stops at once and waits, stopped; if the stream comes back
within ``base_silent_wait_s`` it drives on (unless the bumper was pressed meanwhile:
then it stays stopped and the run ends as a fault); if not, the run ends as a hardware
error (exit 3) whose summary.json says why. Checked on the bytes the fake Create 2
received (real drivers on the pty fakes).

Every step acts on what the robot did (the ``Watch`` sink), never on a timer: the
stream comes back only after the robot has held a number of decisions stopped; a run
that never reaches its condition ends at ``CAP_S`` and fails.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from drivers.create2 import protocol as oi
from robot_app.logbook import read_events
from robot_app.robot_run import run_robot
from robot_app.runner import BASE_HELD
from tests.app.test_robot_faults import CAP_S, Rig, Watch, sim_frames, write_config

WAIT_S = 5.0  # generous for how long a bytes' trip through the fake may take


@pytest.fixture(scope="module")
def frames():
    return sim_frames()


@pytest.fixture
def rig(frames):
    r = Rig(frames)
    yield r
    r.close()


def drives(rig, start=0, stop=None):
    """Drive Direct (left, right) mm/s the fake received, history[start:stop]."""
    return [a for _, op, a in rig.base.state.history[start:stop] if op == oi.DRIVE_DIRECT]


def base_events(w, kind):
    return [e for e in w.events if e.kind == kind and e.data.get("device") == "base"]


def held(w):
    """Decisions held stopped because the base's sensors are silent."""
    return [d for d in w.decisions if d.command.reason == BASE_HELD]


class Marks:
    """Indices into the fake's command history at the test's steps."""

    def __init__(self, rig):
        self.rig = rig
        self.at: dict[str, int] = {}

    def stopped(self, name):
        """Once the wheels are commanded to zero (the fake decodes asynchronously)."""
        assert self.rig.base.wait_for(lambda st: st.last_speeds == (0, 0), WAIT_S)
        self.at[name] = len(self.rig.base.state.history)

    def now(self, name):
        self.at[name] = len(self.rig.base.state.history)


def silence_then_resume(rig, marks, *, press=False, hold_n=8):
    watch = Watch()
    watch.when(lambda w: w.driving(5), lambda w: rig.base.silence_stream())

    def on_stale(w):
        marks.stopped("stopped")
        if press:
            rig.base.set_bump(True, False)  # pressed, but no frame says so yet

    watch.when(lambda w: base_events(w, "stale"), on_stale)

    def resume(w):
        marks.now("resumed")
        rig.base.resume_stream()

    watch.when(lambda w: len(held(w)) >= hold_n, resume)
    return watch


def test_a_silent_stream_stops_the_robot_and_it_drives_on_when_the_stream_is_back(rig, tmp_path):
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    marks = Marks(rig)
    watch = silence_then_resume(rig, marks)
    watch.stop_when(
        lambda w: (
            bool(base_events(w, "reconnect"))
            and sum(d.command.v_mps > 0 for d in w.since("reconnect") or ()) >= 5
        )
    )
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop, base_silent_wait_s=120.0)
    assert s["reason"] == "stop requested" and s["exit_code"] == 0, s
    # the bytes: moving before, zero from the stop until the stream was back, moving after
    a, b = marks.at["stopped"], marks.at["resumed"]
    assert any(d != (0, 0) for d in drives(rig, 0, a))
    during = drives(rig, a, b)
    assert during and all(d == (0, 0) for d in during), during
    assert rig.base.wait_for(lambda st: any(d != (0, 0) for d in drives(rig, b)), WAIT_S)
    # what the robot said
    (stale,) = base_events(watch, "stale")
    (back,) = base_events(watch, "reconnect")
    assert rig.base.port in stale.message and "waiting up to 120 s" in stale.message
    assert "driving on" in back.message
    assert all(d.command.v_mps == 0 and d.command.omega_radps == 0 for d in held(watch))
    gaps = json.loads((Path(s["log_dir"]) / "summary.json").read_text())["base_sensors_silent"]
    assert len(gaps) == 1 and gaps[0]["resumed"] and gaps[0]["for_s"] > 0
    assert rig.stopped()
    # the session replays to the same decisions, the held ones included
    from robot_app.replay_run import run_replay

    rep = run_replay(Path(s["log_dir"]), log_dir=str(tmp_path / "replays"))
    assert rep["check"], rep["check_message"]


def test_a_bump_pressed_while_the_stream_was_silent_keeps_the_robot_stopped(rig, tmp_path):
    """Before: the stream went silent, the bumper was pressed, the robot drove on. Now it
    stopped when the stream went silent, and when the stream is back with the bumper
    pressed it stays stopped: not one command to move after the stop."""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    marks = Marks(rig)
    watch = silence_then_resume(rig, marks, press=True)
    watch.stop_when(lambda w: w.driving(3000))  # never: the run ends by itself
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop, base_silent_wait_s=120.0)
    assert s["reason"] == "fault" and s["exit_code"] == 3, s
    assert "bump" in s["faults"][0], s["faults"]
    after = drives(rig, marks.at["stopped"])
    assert after and all(d == (0, 0) for d in after), after
    assert rig.stopped()
    (back,) = base_events(watch, "reconnect")
    assert "bump" in back.message and "driving on" not in back.message


def test_a_stream_that_does_not_come_back_ends_the_run_saying_why(rig, tmp_path):
    """The wait is short here; nothing depends on its length (the stream never returns)."""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    marks = Marks(rig)
    watch = Watch()
    watch.when(lambda w: w.driving(5), lambda w: rig.base.silence_stream())
    watch.when(lambda w: base_events(w, "stale"), lambda w: marks.stopped("stopped"))
    watch.stop_when(lambda w: w.driving(3000))  # never: the run ends by itself
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop, base_silent_wait_s=1.0)
    assert s["reason"] == "hardware error" and s["exit_code"] == 3, s
    why = s["faults"][0]
    assert rig.base.port in why and "no sensor stream frame" in why
    assert "did not come back within 1 s" in why
    summary = json.loads((Path(s["log_dir"]) / "summary.json").read_text())
    assert summary["exit_code"] == 3 and summary["faults"][0] == why
    (gap,) = summary["base_sensors_silent"]
    assert not gap["resumed"] and gap["for_s"] > 1.0
    after = drives(rig, marks.at["stopped"])
    assert after and all(d == (0, 0) for d in after), after
    assert rig.stopped()
    ev = read_events(Path(s["log_dir"]))
    assert any(e.kind == "fault" and "did not come back" in e.message for e in ev)
