"""The session log's JSON-lines files: NaN and infinity are written as null (JSON has
neither), a torn last line is skipped, a bad line before the end is refused."""

from __future__ import annotations

import dataclasses
import errno
import json
import math
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import FrameLogError
from robot_app.logbook import _Lines, read_jsonl
from robot_app.records import Command, Decision, Detection


def write(tmp_path, records):
    lines = _Lines(tmp_path / "x.jsonl")
    for r in records:
        lines.write(r)
    lines._f.close()
    return tmp_path / "x.jsonl"


def test_finite_records_round_trip(tmp_path):
    recs = [{"a": 1, "b": [0.5, 2], "c": {"d": "e"}}, {"t_s": 1e-9, "n": None}]
    assert read_jsonl(write(tmp_path, recs)) == recs


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_become_null_at_any_depth(tmp_path, bad):
    recs = [{"p": bad, "z": [0.1, bad, {"q": (bad, 2.0)}], "ok": 3.5}]
    path = write(tmp_path, recs)
    text = path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    for line in text.splitlines():
        json.loads(line, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert read_jsonl(path) == [{"p": None, "z": [0.1, None, {"q": [None, 2.0]}], "ok": 3.5}]


def test_torn_last_line_is_skipped_but_a_bad_middle_line_is_refused(tmp_path):
    path = write(tmp_path, [{"i": 0}, {"i": 1}])
    with open(path, "a") as f:
        f.write('{"i": 2, "tor')
    assert read_jsonl(path) == [{"i": 0}, {"i": 1}]
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], "garbage", lines[1]]) + "\n")
    with pytest.raises(FrameLogError, match="line 2"):
        read_jsonl(path)


def test_numpy_scalars_and_arrays_are_written_as_plain_numbers(tmp_path):
    recs = [
        {
            "f32": np.float32(0.25),
            "i64": np.int64(7),
            "b": np.bool_(True),
            "a": np.array([1.5, 2.5]),
            "nan32": np.float32("nan"),
            "deep": [{"n": np.uint8(3), "nan": np.array([np.nan, 1.0])}],
        }
    ]
    assert read_jsonl(write(tmp_path, recs)) == [
        {"f32": 0.25, "i64": 7, "b": True, "a": [1.5, 2.5], "nan32": None,
         "deep": [{"n": 3, "nan": [None, 1.0]}]}
    ]  # fmt: skip


def test_a_nan_probability_written_as_null_reads_back_as_the_same_decision(tmp_path):
    det = Detection("centre", 1.0, 3, math.nan, False, [math.nan] + [0.1] * 8, math.nan,
                    [0.0] * 9, "ab" * 8, 0.3)  # fmt: skip
    dec = Decision(1.0, 3, "centre", Command(0.1, 0.0, "driving", "clear"), {"centre": det})
    path = write(tmp_path, [dec.to_dict()])
    (back,) = [Decision.from_dict(r) for r in read_jsonl(path)]
    assert math.isnan(back.detections["centre"].probability)
    assert back.same_decision(dec) and dec.same_decision(back)
    other = Decision(1.0, 3, "centre", dec.command,
                     {"centre": dataclasses.replace(det, probability=0.5)})  # fmt: skip
    assert not other.same_decision(back) and not back.same_decision(other)


def test_a_write_the_disk_refuses_names_the_file(tmp_path):
    """A full disk (here /dev/full) while writing a session log line: the error names the
    file (the CLI prints strerror and the file name)."""
    lines = _Lines(tmp_path / "x.jsonl")
    lines._f.close()
    lines._f = open("/dev/full", "w", encoding="utf-8")  # every write: ENOSPC
    lines.path = Path("/dev/full")
    with pytest.raises(OSError) as err:
        lines.write({"a": 1})
    assert err.value.filename == "/dev/full" and err.value.errno == errno.ENOSPC
    assert "writing the session log" in err.value.strerror


def test_stops_count_unplanned_stops_not_the_pause_to_fit():
    from robot_app.session import Counter

    c = Counter()
    seq = [("calibrating", 0.05), ("fitting", 0.0), ("driving", 0.2), ("stopped", 0.0),
           ("driving", 0.2), ("avoiding", 0.0)]  # fmt: skip
    for i, (state, v) in enumerate(seq):
        c.decision(Decision(float(i), i, "centre", Command(v, 0.0, state, "x"), {}))
    assert c.stops == 2 and c.avoid_entries == 1
