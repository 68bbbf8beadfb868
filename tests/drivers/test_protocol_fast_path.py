"""The assembler's fast path for ``#Raw`` lines (bytes, no decode) against its general
path (the same lines fed as str, which always take it): the same frames and the same
counts, on real captures with damaged lines of every kind the fast path must refuse."""

import numpy as np
import pytest

from drivers.tmf8820.protocol import FrameAssembler, ParserStats, encode_frame


def _damage(line: str, rng: np.random.Generator) -> str:
    fields = line.split(",")
    k = int(rng.integers(1, len(fields)))
    kind = int(rng.integers(0, 12))
    if kind == 0:
        fields[k] = "-" + fields[k]  # negative
    elif kind == 1:
        fields[k] = "256"  # a count out of range
    elif kind == 2:
        fields[k] = "0" * 12 + "7"  # 13 digits (leading zeros): malformed
    elif kind == 3:
        fields[k] = "0" * (12 - len(fields[k])) + fields[k]  # 12 digits: still valid
    elif kind == 4:
        fields[k] = ""  # an empty field
    elif kind == 5:
        del fields[k]  # one field short
    elif kind == 6:
        fields.insert(k, "1")  # one field too many
    elif kind == 7:
        fields[k] = fields[k] + " "  # stray space
    elif kind == 8:
        fields[1] = str(int(rng.choice([128, 64, 65, 66])))  # address: foreign or not 7-bit
    elif kind == 9:
        fields[2] = str(int(rng.choice([30, 99, 0, 29])))  # sub-packet out of range or moved
    elif kind == 10:
        return line + "\r" * int(rng.integers(1, 3))  # tolerated line endings
    else:
        fields[k] = "+" + fields[k]
    return ",".join(fields)


@pytest.mark.parametrize("seed", range(4))
def test_fast_path_matches_the_general_path_on_damaged_streams(real_frames, seed):
    rng = np.random.default_rng(seed)
    lines = []
    for f in real_frames[seed * 40 : seed * 40 + 40]:
        for line in encode_frame(f):
            lines.append(_damage(line, rng) if rng.random() < 0.02 else line)
    fast_stats, slow_stats = ParserStats(), ParserStats()
    fast, slow = FrameAssembler("s0", fast_stats), FrameAssembler("s0", slow_stats)
    got_fast, got_slow = [], []
    for i, line in enumerate(lines):
        a = fast.feed(line.encode("ascii"), float(i))
        b = slow.feed(line, float(i))
        assert (a is None) == (b is None), f"line {i}: {line[:60]!r}"
        if a is not None:
            got_fast.append(a)
            got_slow.append(b)
    assert fast_stats == slow_stats
    assert slow_stats.bad_lines >= 5 and slow_stats.frames >= 5  # the damage was exercised
    for a, b in zip(got_fast, got_slow, strict=True):
        assert a.same_measurement(b) and a.t_s == b.t_s


def _whole_frame(lines: list[str], fn) -> list[str]:
    return [fn(line) if line.startswith("#Raw") else line for line in lines]


def _set_field(k: int, value: str):
    def fn(line: str) -> str:
        fields = line.split(",")
        fields[k] = value
        return ",".join(fields)

    return fn


@pytest.mark.parametrize(
    ("fn", "frames"),
    [
        (lambda line: line, 1),
        (lambda line: line + "\r\r", 1),
        (_set_field(1, "000000000065"), 1),  # 12 digits: valid
        (_set_field(1, "0000000000065"), 0),  # 13 digits: malformed
        (_set_field(1, "128"), 0),  # not a 7-bit address, on every line and the #Obj
        (_set_field(5, "00000000255"), 1),
        (_set_field(5, "256"), 0),
        (_set_field(5, "-0"), 1),  # the general path reads -0 as 0: valid
    ],
)
def test_whole_frames_through_both_paths(real_frames, fn, frames):
    lines = _whole_frame(encode_frame(real_frames[10]), fn)
    if fn(lines[0]).split(",")[1] == "128":
        lines[-1] = lines[-1].replace("#Obj,65,", "#Obj,128,", 1)
    out = []
    for as_bytes in (True, False):
        stats = ParserStats()
        asm = FrameAssembler("s0", stats)
        got = [asm.feed(line.encode() if as_bytes else line, 1.0) for line in lines]
        out.append(([g for g in got if g is not None], stats))
    (fast, fast_stats), (slow, slow_stats) = out
    assert fast_stats == slow_stats
    assert len(fast) == len(slow) == frames
    assert all(a.same_measurement(b) for a, b in zip(fast, slow, strict=True))
