"""`robot-app dataset`, `eval` and `record` as a user runs them."""

import io
import json
import subprocess
import sys

import numpy as np
import pytest

from drivers.framelog import FrameLogReader
from drivers.tmf8820.fake import FakeTMF8820
from robot_app.cli import main
from robot_app.evaluation.datasets import load_dataset, plane_sweep_path

# a config or data error: 1 from this branch's CLI, 2 (usage/config) from main's
BAD_INPUT = (1, 2)


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "robot_app.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_dataset_is_deterministic_and_eval_writes_the_cliff_report(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    r = run("dataset", "cliff", "--out", str(a), "--seed", "4", "--rays", "16")
    assert r.returncode == 0, r.stderr
    assert "wrote 90 frames" in r.stdout and "dataset cliff" in r.stderr  # the progress bar
    assert main(["dataset", "cliff", "--out", str(b), "--seed", "4", "--rays", "16"]) == 0
    for name in ("frames.tmflog", "labels.jsonl"):
        assert (a / name).read_bytes() == (b / name).read_bytes()
    # refuses to overwrite
    r = run("dataset", "cliff", "--out", str(a), "--rays", "16")
    assert r.returncode in BAD_INPUT and "exists" in r.stderr

    out = tmp_path / "report"
    r = run("eval", str(a), "--out", str(out), "--repeats", "0")
    assert r.returncode == 0, r.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert set(m["cliff"]["auroc"]) == {"histogram", "peaks", "distances"}
    for c in m["cliff"]["cliff"].values():
        assert len(c["rate"]) == 15 and 0.0 <= c["range_m"] <= 0.75
    report = (out / "report.md").read_text()
    assert "Every cliff detected up to" in report and "| 35 cm |" in report  # the paper
    assert (out / "cliff_roc.png").stat().st_size > 1000
    assert "fit_samples" not in m["cliff"]


@pytest.mark.slow
def test_eval_all_generates_every_dataset_and_one_report(tmp_path, capsys):
    out = tmp_path / "rep"
    args = ["eval", "--all", "--out", str(out), "--rays", "16", "--repeats", "0"]
    assert main([*args, "--workers", "2"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"forward", "topdown", "cliff"}
    m = metrics["forward"]
    assert m["n_frames"] == 550 and set(m["auroc"]) == {"histogram", "peaks", "distances"}
    assert len(m["per_object"]["histogram"]) == 8
    assert set(m["per_surface"]) == {
        "white_paper",
        "patterned_carpet",
        "solid_carpet",
        "tile",
        "wood",
        "average",
    }
    assert len(m["ablation"]) == 6 and "fit_samples" not in m  # --repeats 0
    assert m["detection_vs_distance"]["histogram"]["fpr"] < 0.05
    assert m["timing_s"]["dataset"] > 0 and m["timing_s"]["eval"] > 0
    assert len(metrics["topdown"]["per_object"]["histogram"]) == 6
    assert "per_surface" not in metrics["topdown"] and "cliff" in metrics["cliff"]
    report = (out / "report.md").read_text()
    for needle in (
        "Table I",
        "Table II",
        "Table III",
        "(0.84)",
        "which column",
        "Emulator: commit",
        "Forward-facing study (seed 0): dataset",
        "Where the simulation and the paper disagree",
        "Cliff range",
    ):
        assert needle in report, needle
    for png in (
        "forward_roc",
        "forward_detection_vs_distance",
        "topdown_roc",
        "cliff_cliff",
    ):
        assert (out / f"{png}.png").stat().st_size > 1000
    assert "forward study:" in capsys.readouterr().out
    assert not (out / "seeds.json").exists()  # one seed: no seeds section


@pytest.mark.slow
def test_eval_all_over_two_seeds_with_a_baseline(tmp_path):
    base, out = tmp_path / "base", tmp_path / "rep"
    args = ["eval", "--all", "--rays", "16", "--repeats", "0", "--workers", "2"]
    assert main([*args, "--out", str(base), "--seed", "7"]) == 0
    baseline = base / "metrics.json"
    assert main([*args, "--out", str(out), "--seeds", "2", "--baseline", str(baseline)]) == 0
    rec = json.loads((out / "seeds.json").read_text())
    assert rec["seeds"] == [0, 1] and len(rec["per_seed"]) == 2
    first = json.loads((out / "metrics.json").read_text())  # the tables: the first seed's
    assert first["forward"]["source"].endswith("--seed 0 --rays 16")
    assert rec["per_seed"][0]["Table I overall AUROC, histograms"] == pytest.approx(
        first["forward"]["auroc"]["histogram"], abs=1e-12
    )
    s = rec["summary"]["Table I overall AUROC, histograms"]
    assert s["n"] == 2 and s["min"] <= s["mean"] <= s["max"]
    report = (out / "report.md").read_text()
    assert "## Over 2 dataset seeds (0, 1)" in report and "means over 2 seeds" in report
    assert "Baseline run" in report and "seed 7" in report
    assert all(c["of"] == 2 for c in rec["conclusions"])


def test_eval_seeds_and_baseline_errors_name_what_is_wrong(tmp_path, capsys):
    out = tmp_path / "x"
    assert main(["eval", str(plane_sweep_path()), "--out", str(out), "--seeds", "2"]) == 2
    assert "--seeds and --baseline go with --all" in capsys.readouterr().err
    assert main(["eval", "--all", "--out", str(out), "--seeds", "0"]) == 2
    assert "--seeds" in capsys.readouterr().err
    bad = tmp_path / "m.json"
    bad.write_text("{not json")
    assert main(["eval", "--all", "--out", str(out), "--baseline", str(bad)]) == 2
    assert "m.json" in capsys.readouterr().err
    bad.write_text(json.dumps({"forward": {"n": 1}}))
    assert main(["eval", "--all", "--out", str(out), "--baseline", str(bad)]) == 2
    assert "not an eval metrics.json" in capsys.readouterr().err
    assert main(["eval", "--all", "--out", str(out), "--baseline", str(tmp_path / "no")]) == 2
    assert "cannot read" in capsys.readouterr().err
    assert not out.exists()  # nothing was run or written


def test_eval_on_the_lab_plane_sweep_and_bad_arguments(tmp_path):
    out = tmp_path / "lab"
    assert main(["eval", str(plane_sweep_path()), "--out", str(out), "--repeats", "0"]) == 0
    m = json.loads((out / "metrics.json").read_text())["lab_plane"]
    assert m["auroc"]["histogram"] > 0.95 and "fit_samples" not in m
    assert main(["eval", "--out", str(out)]) in BAD_INPUT  # neither a dataset nor --all
    assert main(["eval", str(tmp_path / "nothing"), "--out", str(out)]) in BAD_INPUT


def test_record_captures_labelled_frames_from_the_sensor(tmp_path, monkeypatch, capsys):
    from robot_app.evaluation.simdata import forward_captures, render_capture

    caps = forward_captures(0)[:3]
    frames = [render_capture(c, 16)[0] for c in caps]
    cfg = tmp_path / "robot.yaml"
    out = tmp_path / "rec"
    script = (
        "\n".join(
            [
                "tile",
                "none",
                "",
                "",
                "",  # three bare-tile captures
                "l",
                "",
                "fork",
                "0.3",
                "",
                "",  # two fork captures at 0.3 m on the same tile
                "l",
                "wood",
                "none",
                "",  # one bare wood capture
                "q",
            ]
        )
        + "\n"
    )
    with FakeTMF8820(frames, fps=30.0, loop=True) as fake:
        cfg.write_text(f"sensors:\n  - {{port: {fake.port}, roll_deg: 0}}\n")
        monkeypatch.setattr(sys, "stdin", io.StringIO(script))
        assert main(["record", "--config", str(cfg), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "capture 6: wood / none (fit)" in text and "6 captures" in text
    ds = load_dataset(out)
    assert ds.object.tolist() == ["none"] * 3 + ["fork"] * 2 + ["none"]
    assert ds.surface.tolist() == ["tile"] * 5 + ["wood"]
    assert ds.split.tolist() == ["fit", "test", "fit", "test", "test", "fit"]
    assert np.isnan(ds.distance_m[0]) and ds.distance_m[3] == 0.3
    assert ds.meta["kind"] == "recorded"
    # every captured frame is one the sensor sent
    sent = {f.histograms.tobytes() for f in frames}
    assert all(f.histograms.tobytes() in sent for f in FrameLogReader(out / "frames.tmflog"))

    # a second session continues the dataset
    with FakeTMF8820(frames, fps=30.0, loop=True) as fake:
        monkeypatch.setattr(sys, "stdin", io.StringIO("wood\nnone\n\n"))  # ends at EOF
        assert main(["record", "--port", fake.port, "--out", str(out)]) == 0
    ds = load_dataset(out)
    assert len(ds) == 7 and ds.split[-1] == "test"  # the second bare wood capture

    # quitting before any capture leaves a dataset that can still be continued
    empty = tmp_path / "empty"
    with FakeTMF8820(frames, fps=30.0, loop=True) as fake:
        monkeypatch.setattr(sys, "stdin", io.StringIO("tile\nnone\nq\n"))
        assert main(["record", "--port", fake.port, "--out", str(empty)]) == 0
        monkeypatch.setattr(sys, "stdin", io.StringIO("tile\nnone\n\nq\n"))
        assert main(["record", "--port", fake.port, "--out", str(empty)]) == 0
    assert len(load_dataset(empty)) == 1


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("sensors: []\n", "sensors: expected a list"),
        ("sensors:\n  - {name: s0}\n", "sensors[0].port"),
        ("port: [1]\n", "port: expected"),
        (":\n  - [", "not valid YAML"),
    ],
)
def test_record_config_errors_are_clear(tmp_path, capsys, text, message):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    assert main(["record", "--config", str(cfg), "--out", str(tmp_path / "o")]) in BAD_INPUT
    assert message in capsys.readouterr().err


def test_record_on_a_missing_port_is_a_hardware_error(tmp_path, capsys):
    assert main(["record", "--port", str(tmp_path / "no-such-tty"), "--out", str(tmp_path)]) == 3
    assert "cannot open" in capsys.readouterr().err
