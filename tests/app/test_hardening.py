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
