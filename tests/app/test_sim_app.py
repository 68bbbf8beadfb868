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


def test_replay_with_another_range_differs(session, tmp_path):
    cfg = tmp_path / "short.yaml"
    cfg.write_text("range_m: 0.3\n")
    s = run_replay(Path(session["log_dir"]), config=cfg, log_dir=str(tmp_path))
    assert not s["check"]  # other models, other decisions


@pytest.mark.parametrize("seed", [1, 2])
def test_a_simulated_run_is_deterministic(tmp_path, seed):
    a = _run(tmp_path / "a", seed=seed, duration=12.0)
    b = _run(tmp_path / "b", seed=seed, duration=12.0)
    da, db = a["_decisions"], b["_decisions"]
    assert len(da) == len(db) > 0
    assert all(x.same_decision(y) for x, y in zip(da, db))
    assert [x.pose for x in da] == [y.pose for y in db]


def test_a_baseline_detector_runs_the_same_loop(tmp_path):
    s = _run(tmp_path, detector="peaks", duration=12.0)
    assert s["detector"] == "peaks" and s["distance_m"] > 0


def test_a_fall_is_recorded_with_its_place(tmp_path):
    s = _run(
        tmp_path, world=ROOT / "configs/worlds/cliff.yaml", duration=60.0, detector="distances"
    )
    # the on-sensor distances may or may not see the table edge in time; either way the
    # run ends inside the table or with the fall on record
    if s["falls"]:
        fall = s["falls"][0]
        assert fall["position"] and "fall" in fall["message"]
    else:
        assert s["reason"] in ("duration", "collision")


def test_kill_9_leaves_a_log_that_replays(tmp_path):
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
            "--realtime",
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            dirs = list(tmp_path.glob("*-sim"))
            if dirs and (dirs[0] / "models" / "models.json").exists():
                break
            time.sleep(0.2)
        time.sleep(2.0)  # a few driving decisions
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    d = next(tmp_path.glob("*-sim"))
    assert not (d / "summary.json").exists()
    s = run_replay(d, log_dir=str(tmp_path / "replays"))
    assert s["recorded_decisions"] > 0
    # every complete decision replays identically; the replay may have one more frame
    # than decisions (a frame logged whose decision the kill cut off)
    replayed = s["recorded_decisions"]
    assert s["check"] or "recorded" in s["check_message"], s["check_message"]
    assert replayed > 30
