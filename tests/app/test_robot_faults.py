"""The robot's code path on pty fakes: real TMF8820 and Create 2 drivers, real bytes.

Every fault path ends with the fake Create 2 having received a stop.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
import threading
from pathlib import Path

import pytest
import yaml

from drivers.create2.fake import FakeCreate2
from drivers.errors import ModelFileError
from drivers.tmf8820.fake import FakeTMF8820
from robot_app.config import load_config
from robot_app.logbook import read_events
from robot_app.robot_run import run_robot

ROOT = Path(__file__).resolve().parents[2]
NAMES = ("right", "centre", "left")


def sim_frames(n=40, seed=0):
    """Noisy frames of the clear floor, per sensor, from the stationary simulated robot."""
    from sim.env import SimEnv
    from sim.world import load_world

    env = SimEnv(load_world(ROOT / "configs/worlds/default.yaml"), rays_per_zone=16, seed=seed)
    out = {name: [] for name in NAMES}
    while min(len(v) for v in out.values()) < n:
        obs = env.step((0.0, 0.0))[0]
        for name, f in obs.items():
            out[name].append(f)
    return out


@pytest.fixture(scope="module")
def frames():
    return sim_frames()


def write_config(tmp_path, fakes, base_port, **over):
    doc = {
        "sensors": [
            {"name": n, "port": f.port, "position_m": [0.15, y, 0.1], "yaw_deg": yaw, "roll_deg": 0}
            for (n, f), y, yaw in zip(fakes.items(), (-0.08, 0, 0.08), (-30, 0, 30))
        ],
        "base": {"type": "create2", "port": base_port},
        "detector": {"target_fpr": 0.1},
        "calibration": {"frames": 12, "validation_frames": 0, "time_limit_s": 20},
        "timeouts": {"sensor_timeout_s": 0.6, "reconnect_min_s": 0.1, "reconnect_max_s": 0.2},
        "log_dir": str(tmp_path / "logs"),
    }
    doc.update(over)
    p = tmp_path / "robot.yaml"
    p.write_text(yaml.safe_dump(doc))
    return load_config(p)


class Rig:
    def __init__(self, frames, fps=20.0):
        self.base = FakeCreate2().start()
        self.sensors = {n: FakeTMF8820(frames[n], fps=fps, loop=True).start() for n in NAMES}

    def stopped(self, wait_s=2.0):
        """The fake has received zero wheel speeds and Stop (its thread decodes bytes
        asynchronously, so give it a moment)."""
        return self.base.wait_for(
            lambda st: st.left_mmps == 0 and st.right_mmps == 0 and st.mode == "off", wait_s
        )

    def close(self):
        for f in self.sensors.values():
            f.stop()
        self.base.stop()


@pytest.fixture
def rig(frames):
    r = Rig(frames)
    yield r
    r.close()


class Watch:
    """A sink that follows the run as it goes, for tests that act on what the robot does
    (never on how long it took): ``states`` (each new state, in order), ``events``,
    ``decisions``; ``when(predicate, action)`` runs ``action(watch)`` once, the first
    time ``predicate(watch)`` holds after a record; ``stop`` (for ``run_robot(stop=)``)
    ends the run once set."""

    critical = False

    def __init__(self):
        self.stop = threading.Event()
        self.states: list[str] = []
        self.events = []
        self.decisions = []
        self._rules: list = []

    def when(self, predicate, action):
        self._rules.append([predicate, action])
        return self

    def stop_when(self, predicate):
        return self.when(predicate, lambda w: w.stop.set())

    def _check(self):
        for rule in list(self._rules):
            if rule in self._rules and rule[0](self):
                self._rules.remove(rule)
                rule[1](self)

    def event(self, ev):
        self.events.append(ev)
        if ev.kind == "state":
            self.states.append(ev.data.get("new"))
        self._check()

    def decision(self, dec):
        self.decisions.append(dec)
        self._check()

    def driving(self, n=1):
        """At least ``n`` decisions to drive or avoid."""
        return sum(d.command.state in ("driving", "avoiding") for d in self.decisions) >= n

    def since(self, kind):
        """Decisions after the first event of ``kind`` (None before it)."""
        marks = [e for e in self.events if e.kind == kind]
        if not marks:
            return None
        return [d for d in self.decisions if d.t_s > marks[0].t_s]

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


CAP_S = 60.0  # a run's duration cap: it ends on a condition long before, or the test fails


def moved(rig):
    return any(op == 145 and args != (0, 0) for _, op, args in rig.base.state.history)


def test_calibrate_then_drive_on_the_fakes(rig, tmp_path):
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    said: list[str] = []
    watch = Watch().stop_when(lambda w: w.driving(60))
    s = run_robot(cfg, duration_s=CAP_S, progress=said.append, sinks=[watch], stop=watch.stop)
    assert s["exit_code"] == 0 and s["reason"] == "stop requested", s
    # event lines carry run time, not the host's monotonic clock
    times = [float(x.split("]")[0].strip("[ s")) for x in said if x.startswith("[")]
    assert times and all(0.0 <= t < 60.0 for t in times), said
    assert all(v >= 12 for v in s["frames"].values())
    assert moved(rig)  # it drove (calibration speed at least)
    assert rig.base.wait_for(lambda st: st.mode == "off", 2.0) and rig.stopped()
    models = Path(s["models_dir"])
    assert (models / "models.json").exists()
    # the session recorded through the pty fakes replays to the same decisions
    from robot_app.replay_run import run_replay

    rep = run_replay(Path(s["log_dir"]), log_dir=str(tmp_path / "replays"))
    assert rep["check"], rep["check_message"]
    assert rep["path_from"] == "odometry" and rep["distance_m"] > 0.05  # the Create 2's encoders
    # the saved models drive again without calibrating
    watch = Watch().stop_when(lambda w: w.driving(20))
    s2 = run_robot(cfg, models=models, duration_s=CAP_S, sinks=[watch], stop=watch.stop)
    ev = read_events(Path(s2["log_dir"]))
    assert not any(e.kind == "calibration" for e in ev)
    assert rig.stopped()
    # ... and that session holds the models it drove with, so it replays too
    rep2 = run_replay(Path(s2["log_dir"]), log_dir=str(tmp_path / "replays"))
    assert rep2["recorded_decisions"] > 0 and rep2["check"], rep2["check_message"]
    # a model file swapped for another sensor's is refused (the index records each hash)
    import shutil

    swapped = tmp_path / "swapped"
    shutil.copytree(models, swapped)
    shutil.copy(swapped / "left.npz", swapped / "centre.npz")
    with pytest.raises(ModelFileError, match=r"centre\.npz: its model .* is not the one"):
        run_robot(cfg, models=swapped, duration_s=1.0)


def test_an_unplugged_sensor_stops_the_robot(rig, tmp_path):
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    watch = Watch().when(lambda w: w.driving(), lambda w: rig.sensors["left"].unplug())
    watch.stop_when(lambda w: len(w.since("disconnect") or ()) >= 10)
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop)
    assert s["reason"] == "stop requested", s
    ev = read_events(Path(s["log_dir"]))
    down = [e for e in ev if e.kind == "disconnect"]
    assert down and down[0].data["sensor"] == "left"
    assert down[0].message.startswith("left: ") and not down[0].message.startswith("left: left")
    # the decisions that follow the disconnect, until the sensor is back, are stops
    decisions = [
        json.loads(x) for x in (Path(s["log_dir"]) / "decisions.jsonl").read_text().splitlines()
    ]
    after_seq = down[0].data["after_seq"]
    up = [e for e in ev if e.kind == "reconnect"]
    until = up[0].data["after_seq"] if up else 10**9
    held = [d for d in decisions if after_seq < d["seq"] <= until]
    assert held and all(
        d["command"]["v_mps"] == 0 and d["command"]["omega_radps"] == 0 for d in held
    )
    assert all(d["state"] == "stopped" for d in held)
    assert rig.stopped()


def test_a_stalled_sensor_stops_the_robot_until_it_is_fresh(rig, tmp_path):
    """Event-driven, not timed: the sensor stalls once the robot drives, and stays stalled
    until the robot has stopped for it; the run ends once the robot drives on. (Before:
    a 1.5 s stall on a 2 s timer, which under load fell into calibration.)"""
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    centre = rig.sensors["centre"]
    watch = Watch().when(lambda w: w.driving(), lambda w: centre.stall(None))
    watch.when(lambda w: "stopped" in w.states, lambda w: centre.resume())

    def went_on(w):
        return "stopped" in w.states and any(
            x in ("driving", "avoiding") for x in w.states[w.states.index("stopped") + 1 :]
        )

    watch.stop_when(went_on)
    s = run_robot(cfg, duration_s=CAP_S, sinks=[watch], stop=watch.stop)
    assert s["reason"] == "stop requested", s
    ev = read_events(Path(s["log_dir"]))
    st = [e.data.get("new") for e in ev if e.kind == "state"]
    i = st.index("stopped")
    assert any(x in ("driving", "avoiding") for x in st[i + 1 :])  # it went on when fresh
    (why,) = [e.message for e in ev if e.kind == "state" and e.data.get("new") == "stopped"]
    assert "no frame for 0.6 s: centre" in why
    assert rig.stopped()


def test_unusable_calibration_frames_are_refused(tmp_path, frames):
    import numpy as np

    dead = [
        f.__class__(**{**f.__dict__, "histograms": np.zeros((9, 128), np.uint32)})
        for f in frames["centre"]
    ]
    bad = dict(frames, centre=dead)
    r = Rig(bad)
    try:
        cfg = write_config(tmp_path, r.sensors, r.base.port)
        s = run_robot(cfg, duration_s=CAP_S)
        assert s["exit_code"] == 3 and s["reason"] == "fault"
        assert any("centre" in f for f in s["faults"]), s["faults"]
        assert r.stopped()
    finally:
        r.close()


def test_an_exception_in_the_loop_stops_the_motors_first(rig, tmp_path):
    cfg = write_config(tmp_path, rig.sensors, rig.base.port)
    order = []

    class Boom:
        critical = True

        def __getattr__(self, name):
            return lambda *a, **k: None

        def decision(self, dec):
            if dec.command.state == "driving":
                raise RuntimeError("a broken sink")

        def close(self):
            order.append(("close", rig.stopped()))

    with pytest.raises(RuntimeError, match="broken sink"):
        run_robot(cfg, duration_s=CAP_S, sinks=[Boom()])
    assert rig.stopped()
    assert order and order[0][1] is True  # the motors were stopped before the logs closed


SIGINT_SCRIPT = textwrap.dedent("""
    import json, sys, threading, time, os, signal, yaml
    sys.path.insert(0, {root!r})
    from tests.app.test_robot_faults import Rig, sim_frames, write_config
    from pathlib import Path
    from robot_app.cli import main
    rig = Rig(sim_frames(30))
    cfg = write_config(Path({tmp!r}), rig.sensors, rig.base.port)
    def interrupt():  # once the wheels turn (not after a time that load can stretch)
        if rig.base.wait_for(lambda st: st.left_mmps != 0, 60.0):
            os.kill(os.getpid(), signal.SIGINT)
    threading.Thread(target=interrupt, daemon=True).start()
    code = main(["calibrate-then-drive", "--config", str(Path({tmp!r}) / "robot.yaml"),
                 "--duration", "30"])
    print(json.dumps({{"code": code, "stopped": rig.stopped(), "moved": any(op == 145 and a != (0, 0) for _, op, a in rig.base.state.history)}}))
    rig.close()
""")


@pytest.mark.slow  # a whole CLI run in a subprocess: ~18 s on the 2-core VM
@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_ctrl_c_exits_130_with_the_motors_stopped(tmp_path, inherited):
    """``ignored``: started in the background by a script, the process inherits SIGINT
    ignored (SIG_IGN); the run must still stop on it (before: it drove on to the end of
    --duration and exited 0)."""
    import signal

    script = SIGINT_SCRIPT.format(root=str(ROOT), tmp=str(tmp_path))

    def ignore_sigint():
        signal.signal(signal.SIGINT, signal.SIG_IGN)

    out = subprocess.run(
        [sys.executable, "-c", script],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=ignore_sigint if inherited == "ignored" else None,
    )
    last = out.stdout.strip().splitlines()[-1]
    res = json.loads(last)
    assert res == {"code": 130, "stopped": True, "moved": True}, out.stderr[-2000:]


@pytest.mark.slow  # two calibrations: ~17 s on the 2-core VM
def test_calibrate_append_builds_one_model_over_two_floors(tmp_path):
    """The paper's "All" model: calibrate on one floor into DIR, then on another floor
    with --append DIR; the models in DIR are fitted on both floors' frames."""
    import json as _json

    models = tmp_path / "all-floors"
    counts = []
    for seed in (0, 1):  # two "floors": two differently textured stretches
        r = Rig(sim_frames(20, seed=seed))
        try:
            cfg = write_config(tmp_path, r.sensors, r.base.port)
            s = run_robot(cfg, calibrate_only=True, append=models)
            assert s["reason"] == "calibrated" and s["exit_code"] == 0, s
            assert r.stopped()
        finally:
            r.close()
        counts.append(_json.loads((models / "models.json").read_text())["centre"]["frames"])
    assert counts == [12, 24]


def test_config_port_mistakes_are_refused_before_any_hardware_opens(tmp_path, frames):
    """Two sensors on one port, or a sensor without one, are config errors named before
    the base is opened (a missing Create 2 would otherwise hide them)."""
    from drivers.errors import ConfigError

    fakes = {n: type("P", (), {"port": "/dev/ttyACM0"})() for n in NAMES}
    with pytest.raises(ConfigError, match="are both on port /dev/ttyACM0"):
        cfg = write_config(tmp_path, fakes, "/dev/does-not-exist")  # refused at config check
        run_robot(cfg, duration_s=1.0)
    assert not (tmp_path / "logs").exists()  # refused before a session folder was made


def test_a_base_that_cannot_open_leaves_a_session_folder_that_says_why(tmp_path, frames):
    from drivers.errors import DriverError

    fakes = {n: type("P", (), {"port": f"/dev/no-such-{n}"})() for n in NAMES}
    cfg = write_config(tmp_path, fakes, "/dev/no-such-create2")
    with pytest.raises(DriverError):
        run_robot(cfg, duration_s=1.0)
    (d,) = (tmp_path / "logs").glob("*-robot")
    summary = json.loads((d / "summary.json").read_text())
    assert summary["exit_code"] == 3 and summary["reason"] == "hardware error"
    # every device that cannot open is named, not only the first (before: the base only)
    for port in ("no-such-create2", *(f"no-such-{n}" for n in NAMES)):
        assert port in summary["faults"][0], summary["faults"]
    assert "4 of 4 devices cannot be opened" in summary["faults"][0]
    ev = read_events(d)
    assert ev and ev[0].kind == "fault" and "hardware error" in ev[0].message
    from drivers.errors import FrameLogError
    from robot_app.replay_run import run_replay

    with pytest.raises(FrameLogError, match="no frames to replay"):
        run_replay(d, log_dir=str(tmp_path / "replays"))
