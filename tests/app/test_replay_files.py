"""Replay of damaged or altered session folders (issue 21): models swapped for other
valid ones, a torn frame log, a runaway line in decisions.jsonl. Each is reported, with
where; memory is bounded (tracemalloc), never timed."""

from __future__ import annotations

import json
import shutil
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import FrameLogError
from drivers.framelog import FrameLogReader
from robot_app.logbook import DECISIONS, FRAMES, MODELS, read_decisions, read_jsonl
from robot_app.records import Command, Decision, Detection

ROOT = Path(__file__).resolve().parents[2]


def _sim(tmp_path_factory, seed: int) -> Path:
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    s = run_sim(
        load_sim_config(ROOT / "configs/sim.yaml"),
        world_path=ROOT / "configs/worlds/default.yaml",
        seed=seed,
        duration_s=20.0,  # calibration (30 + 15 validation frames) ends at 11.25 s
        log_dir=str(tmp_path_factory.mktemp(f"logs{seed}")),
        rays_per_zone=16,
    )
    return Path(s["log_dir"])


@pytest.fixture(scope="module")
def session(tmp_path_factory) -> Path:
    return _sim(tmp_path_factory, 0)


def _detection(name: str, seq: int, model_hash: str) -> Detection:
    return Detection(
        sensor=name,
        t_s=0.1 * seq,
        seq=seq,
        probability=0.1,
        is_deviation=False,
        zone_probability=np.full(9, 0.1),
        log_likelihood=-1.0,
        zone_log_likelihood=np.full(9, -1.0),
        model_hash=model_hash,
        range_m=0.5,
    )


def _decisions(hashes: dict[str, str], n: int = 6) -> list[Decision]:
    names = list(hashes)
    out = []
    for seq in range(n):
        cmd = Command(0.2, 0.0, "driving", "clear")
        dets = {k: _detection(k, seq, h) for k, h in hashes.items()}
        out.append(Decision(0.1 * seq, seq, names[seq % len(names)], cmd, dets))
    return out


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


def _replay(logdir: Path, tmp_path: Path) -> dict:
    from robot_app.replay_run import run_replay

    return run_replay(logdir, log_dir=str(tmp_path / "replays"))


# -- the recorded model_hash ------------------------------------------------------------
@pytest.mark.slow
def test_the_session_replays_as_recorded(session, tmp_path):
    s = _replay(session, tmp_path)
    assert s["check"], s["check_message"]
    assert s["torn_tail"] is False and s["torn_at"] is None


@pytest.mark.slow
def test_models_swapped_for_other_valid_models_are_a_difference(session, tmp_path):
    """Other valid models (refitted from the session's own frames with other settings,
    index and all): the replay refits its own and its decisions match, but the folder
    is not what the session drove with (was: exit 0)."""
    from robot_app.calibration import fit_detectors, load_calibration_frames, save_models
    from robot_app.config import DetectorConfig

    s = _copy(session, tmp_path / "swapped")
    frames = load_calibration_frames(s / MODELS)
    others = fit_detectors(
        frames,
        kind="histogram",
        cfg=DetectorConfig(components=(1, 2), random_state=7),
        ranges_m={k: 0.5 for k in frames},
    )
    save_models(s / MODELS, others, frames)
    got = _replay(s, tmp_path)
    assert got["check"] is False
    msg = got["check_message"]
    assert "not the one the session drove with" in msg and "model_hash" in msg


def test_compare_finds_a_detection_made_by_another_model():
    from robot_app.replay_run import compare

    recorded = _decisions({"left": "a" * 16, "right": "b" * 16})
    assert compare(recorded, recorded) == (True, "all 6 decisions identical")
    replayed = recorded[:3] + _decisions({"left": "a" * 16, "right": "c" * 16})[3:]
    ok, msg = compare(recorded, replayed)
    assert not ok and "decision 3" in msg and "right's model" in msg and "c" * 16 in msg


def test_a_models_folder_that_is_not_the_recorded_one_is_found(tmp_path):
    from robot_app.replay_run import models_folder_difference

    recorded = _decisions({"left": "a" * 16, "right": "b" * 16})
    (tmp_path / MODELS).mkdir()
    index = tmp_path / MODELS / "models.json"
    entry = {"kind": "histogram", "range_m": 0.5}
    index.write_text(json.dumps({"left": {**entry, "hash": "a" * 16}, "right": {**entry, "hash": "b" * 16}}))
    assert models_folder_difference(tmp_path, recorded) is None
    index.write_text(json.dumps({"left": {**entry, "hash": "a" * 16}, "right": {**entry, "hash": "d" * 16}}))
    msg = models_folder_difference(tmp_path, recorded)
    assert msg is not None and "'right'" in msg and "d" * 16 in msg and "b" * 16 in msg
    shutil.rmtree(tmp_path / MODELS)
    assert models_folder_difference(tmp_path, recorded) is None  # never saved any


# -- a torn frame log -------------------------------------------------------------------
@pytest.mark.slow
def test_a_torn_frame_log_is_reported_with_its_offset(session, tmp_path, capsys):
    s = _copy(session, tmp_path / "torn")
    log = s / FRAMES
    n_all = len(FrameLogReader(log).read_all())
    raw = log.read_bytes()
    log.write_bytes(raw[: len(raw) * 2 // 3])  # cut mid-record
    reader = FrameLogReader(log)
    kept = len(reader.read_all())
    assert reader.torn_tail and 0 < kept < n_all
    got = _replay(s, tmp_path)
    assert got["torn_tail"] is True and got["torn_at"] == reader.torn_at
    assert f"torn at byte {reader.torn_at}" in got["check_message"]
    summary = json.loads((Path(got["log_dir"]) / "summary.json").read_text())
    assert summary["torn_at"] == reader.torn_at and "torn at byte" in summary["frame_log"]

    from robot_app.cli import main

    main(["replay", str(s), "--check", "--log-dir", str(tmp_path / "cli")])
    out = capsys.readouterr().out
    check_line = next(line for line in out.splitlines() if "check:" in line)
    assert f"torn at byte {reader.torn_at}" in check_line
    assert sum(f"torn at byte {reader.torn_at}" in line for line in out.splitlines()) >= 2


def test_the_printed_summary_says_where_the_log_was_torn():
    import io

    from robot_app.commands.common import print_summary
    from robot_app.replay_run import torn_note

    note = torn_note(4242, 17)
    assert "torn at byte 4242" in note and "17 complete frames" in note
    assert torn_note(None, 17) == ""
    out = io.StringIO()
    print_summary({"reason": "end of log", "torn_tail": True, "frame_log": note}, out)
    assert "torn at byte 4242" in out.getvalue()


# -- decisions.jsonl read with a bound ----------------------------------------------------
def test_a_runaway_torn_tail_is_damage_read_with_bounded_memory(tmp_path):
    s = tmp_path / "runaway"
    s.mkdir()
    path = s / DECISIONS
    path.write_text("".join(json.dumps(d.to_dict()) + "\n" for d in _decisions({"c": "a" * 16})))
    n_lines = len(path.read_bytes().splitlines())
    assert len(read_decisions(s)) == n_lines
    with path.open("ab") as f:  # 48 MB of a line that never ends (was: all of it in memory)
        chunk = b"x" * (1 << 20)
        for _ in range(48):
            f.write(chunk)
    tracemalloc.start()
    try:
        with pytest.raises(FrameLogError) as err:
            read_decisions(s)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert f"line {n_lines + 1} is longer than" in str(err.value) and str(path) in str(err.value)
    assert peak < 8 * (1 << 20), peak


def test_jsonl_lines_keep_their_meaning(tmp_path):
    p = tmp_path / "x.jsonl"
    p.write_text('{"a": 1}\n{"a": 2}\n{"a": 3, "b": [1, 2\n')  # torn last line: skipped
    assert read_jsonl(p) == [{"a": 1}, {"a": 2}]
    p.write_text('{"a": 1}\n\n\n')  # trailing empty lines: fine
    assert read_jsonl(p) == [{"a": 1}]
    p.write_text('{"a": 1}\nnot json\n{"a": 3}\n')
    with pytest.raises(FrameLogError, match="line 2 is not JSON"):
        read_jsonl(p)
    p.write_text('{"a": 1}\n\n{"a": 3}\n')  # an empty line before a record
    with pytest.raises(FrameLogError, match="line 2 is not JSON"):
        read_jsonl(p)
    p.write_text('{"a": 1}\n' + '{"a": "' + "y" * 200 + '"}\n')
    with pytest.raises(FrameLogError, match="line 2 is longer than 100 bytes"):
        read_jsonl(p, max_line_bytes=100)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_any_cut_of_a_jsonl_file_reads_its_complete_lines(tmp_path, seed):
    """Property over random records and cut points: a file cut anywhere reads as the
    records whose lines are complete (the last possibly torn), never an error."""
    rng = np.random.default_rng(seed)
    records = [{"i": i, "v": rng.normal(size=int(rng.integers(0, 20))).tolist()} for i in range(40)]
    text = "".join(json.dumps(r) + "\n" for r in records).encode()
    p = tmp_path / "cut.jsonl"
    for cut in rng.integers(0, len(text), size=25):
        p.write_bytes(text[:cut])
        got = read_jsonl(p)
        whole = text[:cut].count(b"\n")
        assert got[:whole] == records[:whole] and len(got) in (whole, whole + 1)
