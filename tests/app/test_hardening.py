"""What an adversarial user of the command line tries: bad flag values, damaged session
logs, no terminal, YAML surprises. Each must be a one-line error with the right exit code,
never an internal error or a traceback."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from robot_app.cli import main

ROOT = Path(__file__).resolve().parents[2]


def cli(*args, cwd=None, stdin=subprocess.DEVNULL):
    """The command as a user runs it: a real subprocess."""
    import os

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "robot_app.cli", *args],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=cwd,
        env=env,
        stdin=stdin,
    )


# -- 1. numeric flags ----------------------------------------------------------------------
def test_bad_sim_flags_are_usage_errors_naming_the_flag(tmp_path):
    r = cli("sim", "--seed", "-1", "--log-dir", str(tmp_path))
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "robot-app: error: --seed -1: must be >= 0"
    assert not list(tmp_path.iterdir())  # refused before a session folder is made


@pytest.mark.parametrize(
    "argv, flag",
    [
        (["sim", "--rays", "10"], "--rays 10"),
        (["sim", "--rays", "-4"], "--rays -4"),
        (["sim", "--rays", "0"], "--rays 0"),  # was: silently 256
        (["dataset", "forward", "--seed", "-1"], "--seed -1"),
        (["dataset", "forward", "--rays", "10"], "--rays 10"),
        (["dataset", "forward", "--workers", "0"], "--workers 0"),
        (["eval", "--all", "--rays", "0"], "--rays 0"),
        (["eval", "--all", "--seed", "-3"], "--seed -3"),
        (["eval", "--all", "--workers", "-1"], "--workers -1"),
        (["eval", "--all", "--repeats", "-1"], "--repeats -1"),
        (["record", "--port", "loop://", "--baud", "0"], "--baud 0"),
        (["record", "--port", "loop://", "--timeout", "-1"], "--timeout -1"),
        (["record", "--port", "loop://", "--timeout", "nan"], "--timeout nan"),
        (["calibrate-then-drive", "--duration", "0"], "--duration"),
        (["sim", "--duration", "inf"], "--duration inf: must be > 0 and <= 86400"),  # was: forever
        (["sim", "--duration", "nan"], "--duration nan"),
    ],
)
def test_bad_numeric_flags_are_usage_errors(argv, flag, tmp_path, capsys):
    out = tmp_path / "out"
    extra = ["--out", str(out)] if argv[0] in ("dataset", "eval", "record") else []
    extra += ["--log-dir", str(tmp_path / "logs")] if argv[0] in ("sim",) else []
    assert main(argv + extra) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"robot-app: error: {flag}") and "internal" not in err, err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists() and not (tmp_path / "logs").exists()


def test_the_rays_rule_is_the_configs_rule(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("sim: {rays_per_zone: 10}\n")
    assert main(["sim", "--config", str(cfg), "--log-dir", str(tmp_path)]) == 2
    from_file = capsys.readouterr().err
    assert "sim.rays_per_zone: must be a square number from 1 to 4096, got 10" in from_file


# -- a short simulated session, shared -----------------------------------------------------
@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    s = run_sim(
        load_sim_config(ROOT / "configs/sim.yaml"),
        world_path=ROOT / "configs/worlds/default.yaml",
        seed=0,
        duration_s=12.0,
        log_dir=str(tmp_path_factory.mktemp("logs")),
        rays_per_zone=16,
    )
    return Path(s["log_dir"])


def _copy(session: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(session, dst)
    return dst


# -- 2. a damaged decisions.jsonl / events.jsonl -------------------------------------------
def _tamper(path: Path, n: int, change) -> None:
    import json

    lines = path.read_text().splitlines()
    d = json.loads(lines[n - 1])
    change(d)
    lines[n - 1] = json.dumps(d)
    path.write_text("\n".join(lines) + "\n")


def _driving_line(path: Path) -> int:
    """The number of the first line whose decision carries detections."""
    import json

    for i, line in enumerate(path.read_text().splitlines()):
        if json.loads(line)["sensors"]:
            return i + 1
    raise AssertionError("no decision with detections")


@pytest.mark.parametrize(
    "what, change, expect",
    [
        ("command", lambda d: d.update(command="fast"), "command: expected an object, got 'fast'"),
        ("seq", lambda d: d.pop("seq"), "missing key 'seq'"),
        ("t_s", lambda d: d.update(t_s="soon"), "t_s: expected a number, got 'soon'"),
        ("state", lambda d: d["command"].update(state="flying"), "command: state: expected one"),
        ("v", lambda d: d["command"].pop("v_mps"), "command: missing key 'v_mps'"),
        ("pose", lambda d: d.update(pose=[1, 2]), "pose: expected [x_m, y_m, yaw_rad]"),
        (
            "zones",
            lambda d: next(iter(d["sensors"].values())).update(zone_probability="high"),
            ": zone_probability: expected a list of numbers, got 'high'",
        ),
        ("line", lambda d: d.clear() or d.update(x=1), "missing key 't_s'"),
    ],
)
def test_a_bad_field_in_decisions_is_a_clear_error(session, tmp_path, capsys, what, change, expect):
    d = _copy(session, tmp_path / "s")
    n = _driving_line(d / "decisions.jsonl")
    _tamper(d / "decisions.jsonl", n, change)
    assert main(["replay", str(d), "--check", "--log-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert f"decisions.jsonl: line {n}: " in err and expect in err, err
    assert "internal error" not in err and len(err.strip().splitlines()) == 1


def test_a_bad_field_in_events_is_a_clear_error(session, tmp_path, capsys):
    d = _copy(session, tmp_path / "s")
    _tamper(d / "events.jsonl", 2, lambda e: e.pop("kind"))
    assert main(["replay", str(d), "--log-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "events.jsonl: line 2: missing key 'kind'" in err, err
    _tamper(d / "events.jsonl", 2, lambda e: e.update(kind="state", data=[1]))
    assert main(["replay", str(d), "--log-dir", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "events.jsonl: line 2: data: expected null or an object, got [1]" in err, err


# -- 3. sensors without a terminal ---------------------------------------------------------
def test_the_roll_check_with_stdin_at_its_end_is_a_clear_error(tmp_path):
    import numpy as np

    from drivers.tmf8820.fake import FakeTMF8820
    from drivers.tmf8820.frame import Frame

    rng = np.random.default_rng(0)

    def frame(i):
        h = rng.poisson(200.0, size=(9, 128)).astype(np.uint32)
        d = np.full(9, 300, np.uint16)
        return Frame("s", 0.0, h, np.zeros(128, np.uint32), d, np.full(9, 200, np.uint8))

    with FakeTMF8820(frame, fps=40.0) as fake:
        cfg = tmp_path / "robot.yaml"
        cfg.write_text(f"sensors:\n  - {{name: front, port: {fake.port}}}\n")
        r = cli("sensors", "--config", str(cfg), "--settle", "0", stdin=subprocess.DEVNULL)
    assert r.returncode == 2, r.stderr
    assert "live zones" in r.stdout  # it got as far as asking
    assert r.stderr.strip() == (
        "robot-app: error: the roll check needs answers on a terminal (stdin ended); use "
        "--no-check to only list the sensors and show their live zones"
    )


# -- 5. a replay's session replays ---------------------------------------------------------
def test_a_replay_of_a_replay_checks(session, tmp_path, capsys):
    first = tmp_path / "first"
    assert main(["replay", str(session), "--check", "--log-dir", str(first)]) == 0
    (replay,) = first.glob("*-replay")
    capsys.readouterr()
    assert main(["replay", str(replay), "--check", "--log-dir", str(tmp_path / "second")]) == 0
    out = capsys.readouterr()
    assert "check: PASS: all" in out.out, out.err
    (again,) = (tmp_path / "second").glob("*-replay")
    from drivers.schema import load_yaml

    cfg = load_yaml(again / "config.yaml", "session config")
    assert cfg["replay_of"] == str(replay)
    assert cfg["sim_run"] == load_yaml(session / "config.yaml", "session config")["sim_run"]


# -- 6. what a replay difference names -----------------------------------------------------
@pytest.mark.parametrize(
    "change, expect",
    [
        (
            lambda d: d["sensors"][sorted(d["sensors"])[0]].update(probability=0.5),
            r"(\w+)'s probability: recorded 0.5, replayed \S+ \(by \S+\); the command is the same",
        ),
        (
            lambda d: d["sensors"][sorted(d["sensors"])[-1]]["zone_probability"].__setitem__(
                4, 0.25
            ),
            r"(\w+)'s zone probabilities, zone\(s\) 4: zone 4 recorded 0.25, replayed \S+ \(by",
        ),
        (
            lambda d: d["command"].update(v_mps=d["command"]["v_mps"] + 0.001),
            r"the command \(\w+\): recorded v=\S+ w=\S+, replayed v=",
        ),
        (lambda d: d["command"].update(reason="because"), r"recorded \w+ v=\S+ w=\S+ \(because\)"),
        (lambda d: d.update(seq=d["seq"] + 1000), r"recorded the frame seq \d+ of \w+, replayed"),
        (
            lambda d: d["sensors"][d["sensor"]].update(
                is_deviation=not d["sensors"][d["sensor"]]["is_deviation"]
            ),
            r"(\w+)'s is_deviation: recorded (True|False), replayed (True|False); the command",
        ),
    ],
)
def test_a_replay_difference_names_what_differs(session, tmp_path, capsys, change, expect):
    import re

    d = _copy(session, tmp_path / "s")
    n = _driving_line(d / "decisions.jsonl")
    _tamper(d / "decisions.jsonl", n, change)
    assert main(["replay", str(d), "--check", "--log-dir", str(tmp_path / "r")]) == 1
    (line,) = [x for x in capsys.readouterr().out.splitlines() if "check: DIFFERENT" in x]
    assert f"decision {n - 1} " in line and re.search(expect, line), line


# -- 7. sim --world ------------------------------------------------------------------------
def test_sim_world_a_directory_and_the_help_example_from_another_folder(tmp_path):
    r = cli("sim", "--world", str(tmp_path), "--log-dir", str(tmp_path / "logs"))
    assert r.returncode == 2
    assert r.stderr.strip() == f"robot-app: error: {tmp_path}: is a directory, not a world file"
    # the help's example, run from another folder: the project's world is used, and said
    world = "configs/worlds/table.yaml"
    r = cli("sim", "--world", world, "--duration", "1", "--rays", "16", "--log-dir", "logs",
            cwd=tmp_path)  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert f"sim: --world {world}: not here; using {ROOT / world}" in r.stderr
    assert "world table" in r.stdout
    # given as it is found: nothing said
    r = cli("sim", "--world", world, "--duration", "1", "--rays", "16", "--log-dir",
            str(tmp_path / "logs"), cwd=ROOT)  # fmt: skip
    assert r.returncode == 0 and "not here" not in r.stderr, r.stderr


# -- 8. config sensors in simulation and replay --------------------------------------------
def test_config_sensors_that_are_not_the_worlds_are_refused(session, tmp_path, capsys):
    cfg = tmp_path / "foo.yaml"
    cfg.write_text("sensors: [{name: foo, range_m: 0.4}, {name: centre, range_m: 0.4}]\n")
    logs = tmp_path / "logs"
    assert main(["sim", "--config", str(cfg), "--rays", "16", "--log-dir", str(logs)]) == 2
    err = capsys.readouterr().err
    assert f"{cfg}: sensors: foo is not a sensor of the world " in err, err
    assert "(its sensors: right, centre, left)" in err and not logs.exists()
    assert main(["replay", str(session), "--config", str(cfg), "--log-dir", str(logs)]) == 2
    err = capsys.readouterr().err
    assert f"{cfg}: sensors: foo is not a sensor of the recording {session}" in err, err


def test_config_sensor_fields_other_than_range_are_said_to_be_ignored(
    session, tmp_path, capsys, caplog
):
    cfg = tmp_path / "robot.yaml"
    cfg.write_text(
        "sensors:\n"
        "  - {name: centre, port: /dev/ttyACM1, roll_deg: 90, range_m: 0.45}\n"
        "  - {name: left, range_m: 0.45}\n"
    )
    logs = str(tmp_path / "logs")
    with caplog.at_level("WARNING", logger="robot_app.sim_run"):
        assert main(["replay", str(session), "--config", str(cfg), "--log-dir", logs]) == 0
    (msg,) = [r.getMessage() for r in caplog.records if "only range_m" in r.getMessage()]
    assert msg.startswith(f"{cfg}: in a replay only range_m of each config sensor is used")
    assert msg.endswith("ignored: centre.port, centre.roll_deg"), msg
    caplog.clear()
    cfg.write_text("sensors: [{name: centre, range_m: 0.45}]\n")  # range only: nothing said
    with caplog.at_level("WARNING", logger="robot_app.sim_run"):
        rc = main(["sim", "--config", str(cfg), "--rays", "16", "--duration", "1",
                   "--log-dir", logs])  # fmt: skip
    assert rc == 0 and not [r for r in caplog.records if "only range_m" in r.getMessage()]


# -- 10. cosmetic --------------------------------------------------------------------------
def test_motors_are_named_only_for_the_commands_that_drive():
    from robot_app.cli import DRIVING, build_parser, internal_error

    commands = set(build_parser()._subparsers._group_actions[0].choices)
    assert set(DRIVING) <= commands  # the names are the parser's
    err = RuntimeError("boom")
    for cmd in ("sim", "calibrate-then-drive", "calibrate"):
        assert "(the motors were stopped; run with -v" in internal_error(cmd, err)
    for cmd in ("sensors", "replay", "demo", "eval", "dataset", "record"):
        line = internal_error(cmd, err)
        assert (
            line == "robot-app: internal error: RuntimeError: boom (run with -v for the traceback)"
        )


def test_components_are_echoed_as_written(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("detector: {components: [5, 1]}\n")
    assert main(["sim", "--config", str(cfg), "--log-dir", str(tmp_path / "logs")]) == 2
    assert capsys.readouterr().err.rstrip().endswith("<= 64, got [5, 1]")
