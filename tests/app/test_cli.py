"""The command line as a user runs it: a real subprocess, real output."""

import subprocess
import sys

import pytest

import robot_app


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "robot_app.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_version_and_help():
    r = run("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"robot-app {robot_app.__version__}"
    r = run("--help")
    assert r.returncode == 0 and "demo" in r.stdout and "examples:" in r.stdout
    r = run()
    assert r.returncode == 2 and "usage:" in r.stdout


def test_demo_prints_the_auroc_table_and_saves_a_model(tmp_path):
    r = run("demo", "--save-model", str(tmp_path / "m.npz"))
    assert r.returncode == 0, r.stderr
    assert "histograms (ours)" in r.stdout and "on-sensor distances" in r.stdout
    ours = next(line for line in r.stdout.splitlines() if line.startswith("histograms (ours)"))
    assert float(ours.split()[-1]) >= 0.99
    assert (tmp_path / "m.npz").is_file()


def test_demo_with_a_distance_outside_the_data_is_a_clear_error():
    r = run("demo", "--distance", "3.0")
    assert r.returncode == 2  # a usage error
    assert "robot-app: error:" in r.stderr and "--distance 3.0" in r.stderr


def test_demo_with_too_few_fit_frames_is_a_clear_error():
    r = run("demo", "--band", "0.003")  # two captures in the band: folds cannot fit
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert "robot-app: error:" in r.stderr and "selects 2 fit" in r.stderr


def test_demo_refuses_a_bad_save_path_before_the_run(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for bad in (blocker / "m.npz", tmp_path):
        r = run("demo", "--save-model", str(bad))
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and "--save-model" in r.stderr
        assert "AUROC" not in r.stdout  # refused before fitting anything
    r = run("demo", "--data", "/dev/zero")
    assert r.returncode == 2 and "not a regular file" in r.stderr


@pytest.mark.slow
def test_calibrate_emulator_dry_run_writes_nothing():
    """The fit's determinism against the committed optics is tests/sim/test_optics.py's;
    here: the command runs, prints its table, and a dry run leaves the files alone."""
    from pathlib import Path

    import sim.optics

    optics = Path(sim.optics.__file__).with_name("optics_tmf8820.json")
    before = optics.read_bytes()
    data = Path(robot_app.__file__).parent / "data" / "tmf8820-plane-sweep.json.gz"
    r = run("calibrate-emulator", "--dry-run", str(data))
    assert r.returncode == 0, r.stderr
    assert "dry run" in r.stdout
    assert optics.read_bytes() == before


def test_calibrate_emulator_without_the_file_is_a_clear_error(tmp_path):
    r = run("calibrate-emulator", str(tmp_path / "missing.json"))
    assert r.returncode == 2 and "no such capture file" in r.stderr


def test_the_readme_command_table_lists_every_command_and_flag():
    """Each subcommand has a row in the README's command table, and the row names every
    option its --help has (the table is what a new user reads first)."""
    import argparse
    import re
    from pathlib import Path

    from robot_app.cli import build_parser

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    rows = {
        m.group(1): m.group(0)
        for m in re.finditer(r"^\| `robot-app ([a-z-]+)[^`]*`", readme, flags=re.MULTILINE)
    }
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    assert set(sub.choices) == set(rows), "commands without a README row, or rows without one"
    for name, p in sub.choices.items():
        flags = {o for a in p._actions for o in a.option_strings if o.startswith("--")}
        missing = sorted(f for f in flags - {"--help"} if not re.search(rf"{f}\b", rows[name]))
        assert not missing, f"README row of {name} lacks {missing}"
