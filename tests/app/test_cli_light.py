"""The command line's cheap paths stay cheap (issue 21): ``--help`` and a config error
import neither scikit-learn nor the simulator nor rerun nor matplotlib. Checked by what a
real subprocess has in ``sys.modules`` afterwards, not by timing. The CPU time of the
same paths is printed by ``tests/benchmarks/bench_cli_imports.py``."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("sklearn", "scipy", "pymunk", "sim", "rerun", "matplotlib", "trimesh", "serial")

PROBE = f"""
import contextlib, io, json, sys
from robot_app import cli
runs = []
for argv in json.loads(sys.argv[1]):
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            code = cli.main(argv)
        except SystemExit as exc:
            code = exc.code
    runs.append({{"code": code, "stderr": err.getvalue()}})
heavy = sorted(m for m in sys.modules if m.split(".")[0] in {set(HEAVY)!r})
print(json.dumps({{"runs": runs, "heavy": heavy}}))
"""


def probe_all(*argvs: list[str]) -> tuple[list[dict], list[str]]:
    """Run ``robot-app`` with each argv in turn in one fresh interpreter: each run's exit
    code and stderr, and the heavy modules imported after all of them."""
    out = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(list(argvs))],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr
    got = json.loads(out.stdout.strip().splitlines()[-1])
    return got["runs"], got["heavy"]


def probe(*args: str) -> dict:
    runs, heavy = probe_all(list(args))
    return {**runs[0], "heavy": heavy}


def test_help_imports_nothing_heavy():
    from robot_app.cli import COMMANDS  # noqa: F401  (the list the parser is built from)

    argvs = [["--help"]] + [
        [c, "--help"]
        for c in (
            "sim",
            "replay",
            "calibrate",
            "calibrate-then-drive",
            "demo",
            "calibrate-emulator",
            "eval",
            "dataset",
            "sensors",
            "record",
        )
    ]
    runs, heavy = probe_all(*argvs)
    assert [r["code"] for r in runs] == [0] * len(argvs)
    assert heavy == []


@pytest.mark.parametrize(
    "argv",
    [
        ["sim", "--config", "BAD"],
        ["calibrate-then-drive", "--config", "BAD"],
        ["calibrate", "--config", "BAD"],
        ["replay", "NOSUCH"],
        ["eval", "--out", "OUT"],  # neither a dataset nor --all
    ],
    ids=["sim", "drive", "calibrate", "replay", "eval"],
)
def test_config_errors_import_nothing_heavy(tmp_path, argv):
    bad = tmp_path / "bad.yaml"
    bad.write_text("detector: {kind: magic}\n")
    subs = {"BAD": str(bad), "NOSUCH": str(tmp_path / "no-such-session"), "OUT": str(tmp_path)}
    got = probe(*[subs.get(a, a) for a in argv])
    assert got["code"] == 2, got
    assert got["heavy"] == [], got["heavy"]
    assert got["stderr"].startswith("robot-app: error: "), got["stderr"]


def test_replay_of_a_missing_folder_says_it_does_not_exist(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x")
    (gone, file), _ = probe_all(["replay", str(tmp_path / "gone")], ["replay", str(f)])
    assert "does not exist" in gone["stderr"] and "config.yaml" not in gone["stderr"]
    assert "not a session folder" in file["stderr"] and gone["code"] == file["code"] == 2


def test_an_empty_world_file_says_it_is_empty(tmp_path):
    from drivers.errors import ConfigError
    from sim.world import load_world

    world = tmp_path / "empty.yaml"
    for text in ("", "# nothing here yet\n", "---\n"):
        world.write_text(text)
        with pytest.raises(ConfigError) as err:
            load_world(world)
        msg = str(err.value)
        assert "empty" in msg and "NoneType" not in msg and str(world) in msg


def test_calibrate_help_names_only_its_own_options():
    from robot_app.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    for name, p in sub.choices.items():
        text = p.format_help()
        flags = {o for a in p._actions for o in a.option_strings}
        mentioned = set(__import__("re").findall(r"(?<![\w-])--[a-z][a-z-]+", text))
        assert mentioned <= flags, (name, sorted(mentioned - flags))
