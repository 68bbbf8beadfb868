"""The line protocol: golden round trips on real captures, malformed input, fuzzing."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.tmf8820.frame import Frame
from drivers.tmf8820.protocol import (
    MAX_LINE_BYTES,
    FrameAssembler,
    LineSplitter,
    ParserStats,
    encode_frame,
    encode_stream,
    parse_stream,
)


def test_golden_round_trip_of_every_real_capture(real_frames):
    frames, stats = parse_stream(encode_stream(real_frames))
    assert len(frames) == 159 and stats.frames_dropped == 0 and stats.bad_lines == 0
    assert stats.info_lines == 3
    for a, b in zip(real_frames, frames, strict=True):
        assert a.same_measurement(b)
    # the zero-zone quirk survives: zone 3 all zeros at 7.5 mm and 10 mm
    assert not frames[1].histograms[3].any() and not frames[2].histograms[3].any()


def test_line_format_matches_the_firmware(real_frames):
    lines = encode_frame(real_frames[80])
    assert len(lines) == 31
    assert all(line.startswith("#Raw,65,") for line in lines[:30])
    assert [int(line.split(",")[2]) for line in lines[:30]] == list(range(30))
    assert all(len(line.split(",")) == 131 for line in lines[:30])
    obj = lines[30].split(",")
    assert obj[0] == "#Obj" and len(obj) == 78
    assert [int(v) for v in obj[6:24:2]] == real_frames[80].distances_mm.tolist()
    assert [int(v) for v in obj[42:60:2]] == real_frames[80].distances2_mm.tolist()


def test_crlf_and_startup_and_err_lines(real_frames):
    data = b"#Vers,1.2.3.4\r\nFW downloaded\r\n#Err,42\r\n" + encode_stream(
        real_frames[:2], startup=False
    ).replace(b"\n", b"\r\n")
    frames, stats = parse_stream(data)
    assert len(frames) == 2 and stats.err_lines == 1 and stats.info_lines == 2


def _stream_lines(frames):
    return [line for f in frames for line in encode_frame(f)]


def test_missing_repeated_and_malformed_subpackets_drop_the_frame(real_frames):
    good = real_frames[50:53]
    lines = _stream_lines(good)
    cases = {
        "missing": lines[:5] + lines[6:],
        "repeated": lines[:5] + [lines[4]] + lines[5:],
        "malformed": lines[:5]
        + [lines[5].replace(",12,", ",x,", 1) if ",12," in lines[5] else lines[5][:-3] + ",999"]
        + lines[6:],
        "obj early": lines[:20] + [lines[30]] + lines[31:],
        "value too big": lines[:3] + [lines[3].rsplit(",", 1)[0] + ",256"] + lines[4:],
        "underscore": lines[:3] + [lines[3].rsplit(",", 1)[0] + ",1_0"] + lines[4:],
        # every real capture reports address 65: another one mid-frame is another
        # device's line or a damaged field, and an address is 7 bits
        "other address": lines[:7] + [lines[7].replace("#Raw,65,", "#Raw,66,", 1)] + lines[8:],
        "obj other address": lines[:30]
        + [lines[30].replace("#Obj,65,", "#Obj,64,", 1)]
        + lines[31:],
        "address 8 bits": lines[:2] + [lines[2].replace("#Raw,65,", "#Raw,193,", 1)] + lines[3:],
    }
    for name, case in cases.items():
        frames, stats = parse_stream(("\n".join(case) + "\n").encode())
        assert len(frames) == 2, name
        assert stats.frames_dropped == 1, name
        assert all(a.same_measurement(b) for a, b in zip(good[1:], frames, strict=True)), name


def test_port_opened_mid_frame_resynchronises(real_frames):
    data = encode_stream(real_frames[:3], startup=False)
    frames, _ = parse_stream(data[7000:])  # starts inside frame 0
    assert [f.measurement_num for f in frames] == [f.measurement_num for f in real_frames[1:3]]


def test_line_buffer_is_bounded():
    stats = ParserStats()
    sp = LineSplitter(stats)
    for _ in range(1000):
        assert sp.feed(b"x" * 4096) == []
    assert len(sp._buf) <= MAX_LINE_BYTES and stats.overlong_lines >= 1
    assert sp.feed(b"\n#Vers,1\n") == [b"#Vers,1"]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=6000))
def test_random_bytes_never_raise_and_never_yield_a_bad_frame(data):
    frames, _ = parse_stream(data)
    for f in frames:
        assert f.histograms.shape == (9, 128) and f.histograms.dtype == np.uint32


@settings(
    max_examples=200,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
@given(
    line=st.integers(0, 30),
    pos=st.integers(0, 600),
    junk=st.binary(min_size=0, max_size=8),
    cut=st.booleans(),
)
def test_a_mutated_line_loses_at_most_its_frame_and_the_stream_recovers(
    real_frames, line, pos, junk, cut
):
    lines = [b.encode() for b in encode_frame(real_frames[60])]
    target = lines[line]
    pos = min(pos, len(target))
    lines[line] = target[:pos] + junk + (b"" if cut else target[pos:])
    after = encode_stream(real_frames[61:63], startup=False)
    stats = ParserStats()
    sp, asm = LineSplitter(stats), FrameAssembler("s0", stats)
    out = []
    for raw in sp.feed(b"\n".join(lines) + b"\n" + after):
        f = asm.feed(raw, 0.0)
        if f is not None:
            out.append(f)
    assert len(out) in (2, 3)
    assert out[-2].same_measurement(real_frames[61]) and out[-1].same_measurement(real_frames[62])
    if len(out) == 3:  # the mutation happened to leave a valid line
        assert isinstance(out[0], Frame) and out[0].histograms.shape == (9, 128)


def _reference_parse_ints(line: str, n_fields: int):
    """The field rule written out field by field: a tag, then n_fields - 1 strict decimal
    integers (optional minus, ASCII digits, at most 12 characters)."""
    fields = line.split(",")
    if len(fields) != n_fields:
        return None
    for f in fields[1:]:
        digits = f[1:] if f[:1] == "-" else f
        if not digits or len(f) > 12 or any(c not in "0123456789" for c in digits):
            return None
    return [int(f) for f in fields[1:]]


_FIELD_TEXT = st.one_of(
    st.integers(-(10**11) + 1, 10**12 - 1).map(str),
    st.text(alphabet="0123456789-+_ .e\n\r٣", max_size=14),
)


@settings(max_examples=400, deadline=None)
@given(st.lists(_FIELD_TEXT, min_size=0, max_size=8), st.integers(1, 9))
def test_field_parser_matches_the_field_by_field_rule(fields, n_fields):
    from drivers.tmf8820.protocol import _parse_ints

    line = ",".join(["#Raw", *fields])
    got = _parse_ints(line, n_fields)
    want = _reference_parse_ints(line, n_fields)
    if want is None:
        assert got is None
    else:
        assert got is not None and got.tolist() == want
