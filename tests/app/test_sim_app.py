"""The application in the simulator: calibrate, drive, log; replay reproduces it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from robot_app.commands.common import load_sim_config
from robot_app.logbook import read_decisions, read_events
from robot_app.replay_run import run_replay
from robot_app.sim_run import run_sim

ROOT = Path(__file__).resolve().parents[2]
WORLD = ROOT / "configs/worlds/default.yaml"


def _run(tmp_path, seed=0, duration=20.0, detector=None, world=WORLD):
    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    return run_sim(
        cfg,
        world_path=world,
        seed=seed,
        duration_s=duration,
        log_dir=str(tmp_path),
        rays_per_zone=16,
        detector=detector,
        keep_decisions=True,
    )


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    return _run(tmp_path_factory.mktemp("logs"))


def test_a_session_calibrates_then_drives_and_logs_everything(session):
    d = Path(session["log_dir"])
    for name in ("config.yaml", "frames.tmflog", "decisions.jsonl", "events.jsonl", "summary.json"):
        assert (d / name).is_file(), name
    assert sorted(p.name for p in (d / "models").iterdir()) == [
        "calibration.tmflog",
        "centre.npz",
        "left.npz",
        "models.json",
        "right.npz",
    ]
    summary = json.loads((d / "summary.json").read_text())
    for key in (
        "duration_s",
        "distance_m",
        "frames",
        "frames_dropped",
        "faults",
        "world",
        "seed",
        "collisions",
        "falls",
    ):
        assert key in summary
    assert summary["distance_m"] > 0.3
    states = [e.data.get("new") for e in read_events(d) if e.kind == "state"]
    assert states[:2] == ["fitting", "driving"]
    decisions = read_decisions(d)
    assert len(decisions) == sum(summary["frames"].values())
    assert all(dec.pose is not None for dec in decisions)
    driving = [dec for dec in decisions if dec.command.state in ("driving", "avoiding")]
    assert driving and set(driving[-1].detections) == {"left", "centre", "right"}


def test_replay_check_reproduces_every_decision(session, tmp_path):
    s = run_replay(Path(session["log_dir"]), log_dir=str(tmp_path))
    assert s["check"], s["check_message"]
    assert s["recorded_decisions"] == len(session["_decisions"])


def test_replay_reconstructs_the_path_in_a_world(session, tmp_path):
    s = run_replay(Path(session["log_dir"]), world=WORLD, log_dir=str(tmp_path))
    assert s["path_from"] == "true pose (simulation)"
    assert abs(s["distance_m"] - session["distance_m"]) < 0.05
    # the footprint along the recorded path meets an obstacle only if the run ended so
    assert bool(s["path_contacts"]) == bool(session["collisions"])


def test_replay_with_another_range_differs(session, tmp_path):
    cfg = tmp_path / "short.yaml"
    cfg.write_text("range_m: 0.3\n")
    s = run_replay(Path(session["log_dir"]), config=cfg, log_dir=str(tmp_path))
    assert not s["check"]  # other models, other decisions


def test_replay_takes_an_edited_copy_of_the_sessions_own_config(session, tmp_path):
    """A session's config.yaml (with its run block) may be given back to replay --config;
    unchanged, it replays the same decisions."""
    own = (Path(session["log_dir"]) / "config.yaml").read_text()
    assert "sim_run:" in own
    same = tmp_path / "same.yaml"
    same.write_text(own)
    assert run_replay(Path(session["log_dir"]), config=same, log_dir=str(tmp_path))["check"]


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2])
def test_a_simulated_run_is_deterministic(tmp_path, seed):
    a = _run(tmp_path / "a", seed=seed, duration=12.0)
    b = _run(tmp_path / "b", seed=seed, duration=12.0)
    da, db = a["_decisions"], b["_decisions"]
    assert len(da) == len(db) > 0
    assert all(x.same_decision(y) for x, y in zip(da, db))
    assert [x.pose for x in da] == [y.pose for y in db]


@pytest.mark.slow
def test_a_baseline_detector_runs_the_same_loop(tmp_path):
    s = _run(tmp_path, detector="peaks", duration=12.0)
    assert s["detector"] == "peaks" and s["distance_m"] > 0


EDGE_AHEAD = """
name: edge_ahead
surface:
  - {material: wood, rect: [-1.0, -1.0, 0.35, 1.0]}
below: {depth_m: 0.75, material: solid_carpet}
"""


def test_a_fall_is_recorded_with_its_place(tmp_path):
    """Calibration assumes the floor ahead is clear; here it is not (the table ends
    0.35 m ahead): the robot goes over the edge and the summary says where and what."""
    world = tmp_path / "edge.yaml"
    world.write_text(EDGE_AHEAD)
    s = _run(tmp_path, world=world, duration=30.0)
    assert s["falls"] and not s["collisions"]
    fall = s["falls"][0]
    assert fall["type"] == "edge" and fall["height_m"] < -0.5
    assert 0.2 < fall["position"][0] < 0.6
    assert s["reason"] == "fall" and any("wheel_drop" in f or "cliff" in f for f in s["faults"])
    assert s["exit_code"] == 3  # a fall is a fault, as a wheel drop is on the robot


EDGE_IN_VIEW = """
name: edge_in_view
surface:
  - {material: wood, rect: [-1.0, -1.0, 1.05, 1.0]}
below: {depth_m: 0.75, material: solid_carpet}
"""


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_calibration_does_not_drive_on_toward_an_edge_its_validation_frames_see(tmp_path, seed):
    """The table ends 1.05 m ahead: the calibration's fit frames (the first 0.37 m) do not
    see it, its validation frames do. Extending the calibration on them would drive the
    caster over it at 0.92 m (a fall in seed 0 of the shipped cliff world, before): the
    calibration stops instead, naming what it saw, or the model holds and the robot
    avoids the edge; never a fall."""
    world = tmp_path / "edge.yaml"
    world.write_text(EDGE_IN_VIEW)
    s = _run(tmp_path, seed=seed, world=world, duration=40.0)
    assert not s["falls"], s["falls"]
    stopped = [f for f in s["faults"] if f.startswith("calibration stopped")]
    if stopped:
        assert "a deviation ahead" in stopped[0] and s["exit_code"] == 3, s["faults"]


OPEN_FLOOR = """
name: open_floor
surface:
  - {material: solid_carpet, rect: [-1.0, -50.0, 200.0, 50.0]}
"""


@pytest.mark.slow
def test_kill_9_leaves_a_log_that_replays(tmp_path):
    world = tmp_path / "open.yaml"
    world.write_text(OPEN_FLOOR)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "robot_app.cli",
            "sim",
            "--duration",
            "600",
            "--rays",
            "16",
            "--log-dir",
            str(tmp_path),
            "--world",
            str(world),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            dirs = list(tmp_path.glob("*-sim"))
            if dirs and (dirs[0] / "models" / "models.json").exists():
                break
            time.sleep(0.2)
        while time.monotonic() < deadline:  # some driving decisions, then the kill
            dec = list(tmp_path.glob("*-sim/decisions.jsonl"))
            if dec and dec[0].read_bytes().count(b"\n") > 40:
                break
            time.sleep(0.2)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    d = next(tmp_path.glob("*-sim"))
    assert not (d / "summary.json").exists()
    s = run_replay(d, log_dir=str(tmp_path / "replays"))
    n = s["recorded_decisions"]
    assert n > 30
    # every complete decision replays identically (a last frame whose decision line was
    # still to be written when the kill came is left out of the replay)
    assert s["check"], s["check_message"]


def test_serial_runs_the_real_drivers_on_the_simulator(tmp_path):
    """--serial: emulated frames as the firmware's bytes through pty fakes, read by the
    real TMF8820 driver; commands through the real Create 2 driver to a fake Create 2."""
    from robot_app.serial_sim import run_sim_serial

    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    s = run_sim_serial(
        cfg, world_path=WORLD, seed=0, duration_s=10.0, log_dir=str(tmp_path), rays_per_zone=16
    )
    assert s["reason"] == "duration" and s["exit_code"] == 0, s
    assert s["wheels_stopped_at_end"] and s["distance_m"] > 0.2
    assert all(n >= 30 for n in s["frames"].values()), s["frames"]
    rep = run_replay(Path(s["log_dir"]), log_dir=str(tmp_path / "replays"))
    assert rep["check"], rep["check_message"]


class _InterruptedView:
    """A view that gets Ctrl-C while it holds up the loop (as a view waiting for its
    process does), on its ``at``-th frame."""

    def __init__(self, at: int) -> None:
        self.at, self.n = at, 0

    def frame(self, seq, frame) -> None:
        self.n += 1
        if self.n == self.at:
            raise KeyboardInterrupt

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


@pytest.mark.slow
def test_an_interrupt_inside_a_view_leaves_every_logged_frame_with_its_decision(tmp_path):
    from drivers.framelog import FrameLogReader

    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    s = run_sim(
        cfg,
        world_path=WORLD,
        seed=0,
        duration_s=30.0,
        log_dir=str(tmp_path),
        rays_per_zone=16,
        sinks=[_InterruptedView(at=150)],
    )
    assert s["exit_code"] == 130, s
    d = Path(s["log_dir"])
    frames = FrameLogReader(d / "frames.tmflog").read_all()
    assert len(frames) == len(read_decisions(d)) == 150
    assert run_replay(d, log_dir=str(tmp_path / "replays"))["check"]


def test_replay_skips_a_last_frame_whose_decision_was_never_written(session, tmp_path):
    import shutil

    src = Path(session["log_dir"])
    lines = (src / "decisions.jsonl").read_text().splitlines(keepends=True)
    one, two = tmp_path / "one", tmp_path / "two"
    for dst, cut in ((one, 1), (two, 2)):
        shutil.copytree(src, dst)
        (dst / "decisions.jsonl").write_text("".join(lines[:-cut]))
    s1 = run_replay(one, log_dir=str(tmp_path / "r1"))
    assert s1["check"] and s1["recorded_decisions"] == len(lines) - 1, s1["check_message"]
    # more than one frame without a decision is not an interrupted write: it must differ
    s2 = run_replay(two, log_dir=str(tmp_path / "r2"))
    assert not s2["check"], s2["check_message"]


def test_bare_sim_works_from_any_folder_and_a_missing_world_opens_nothing(tmp_path):
    """The shipped config and world are found from another working folder; a world that
    is not there is refused before a recording is opened or a session folder made."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cli = [sys.executable, "-m", "robot_app.cli", "sim", "--rays", "16"]
    r = subprocess.run(cli + ["--duration", "2", "--log-dir", "logs"], cwd=tmp_path, env=env,
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr
    (d,) = (tmp_path / "logs").glob("*-sim")
    assert json.loads((d / "summary.json").read_text())["world"] == "default"  # its name
    r = subprocess.run(cli + ["--world", "nope.yaml", "--rerun", f"save={tmp_path / 'v.rrd'}",
                              "--log-dir", "more"], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=120)  # fmt: skip
    assert r.returncode == 2 and "nope.yaml: no such world file" in r.stderr, r.stderr
    assert not (tmp_path / "v.rrd").exists() and not (tmp_path / "more").exists()


def test_a_sensor_gap_during_calibration_stops_then_calibration_goes_on(session, tmp_path):
    """A sensor that goes quiet for longer than sensor_timeout_s while the robot calibrates
    stops it (state 'stopped'); its next frames resume calibration, which then fits (this
    crashed with a KeyError on the first frame after the stop). Whether the replay then
    drives is not asked: its validation stretch now falls on frames the recording made
    while driving on among the world's objects, which may extend it or stop it."""
    import shutil

    from drivers.framelog import FrameLogReader, write_frames

    src = Path(session["log_dir"])
    d = tmp_path / "gap"
    shutil.copytree(src, d)
    reader = FrameLogReader(src / "frames.tmflog")
    frames = reader.read_all()
    t0 = frames[0].t_s
    kept = [f for f in frames if not (f.sensor == "left" and 2.0 < f.t_s - t0 < 3.6)]
    assert len(kept) < len(frames)
    (d / "frames.tmflog").unlink()
    write_frames(d / "frames.tmflog", kept, metadata=reader.metadata)
    s = run_replay(d, log_dir=str(tmp_path / "replays"))
    assert not s["check"]  # the gap changed what happened
    states = [e.data.get("new") for e in read_events(Path(s["log_dir"])) if e.kind == "state"]
    assert states[:3] == ["stopped", "calibrating", "fitting"], states
    faults = [e.message for e in read_events(Path(s["log_dir"])) if e.kind == "fault"]
    # a fault only as the calibration's own stop: the recording drove on among objects
    assert all(m.startswith("calibration stopped: a deviation ahead") for m in faults), faults


@pytest.mark.slow
def test_a_session_log_the_disk_refuses_ends_the_run_naming_the_file(tmp_path):
    """A full disk under the session log (here: a 400 kB file-size limit) ends the run
    (motors stopped first) with one line naming the file, not a traceback per frame."""
    code = (
        "import resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        "resource.setrlimit(resource.RLIMIT_FSIZE, (400_000, resource.RLIM_INFINITY))\n"
        "from robot_app.cli import main\n"
        f"sys.exit(main(['sim', '--rays', '16', '--duration', '120', '--log-dir', {str(tmp_path)!r}]))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                       timeout=300, env=dict(os.environ, PYTHONPATH=str(ROOT)))  # fmt: skip
    assert r.returncode == 1, (r.returncode, r.stderr[-2000:])
    assert "Traceback" not in r.stderr
    (line,) = [x for x in r.stderr.splitlines() if x.startswith("robot-app: error:")]
    assert str(tmp_path) in line and "File too large" in line, line
