"""Frame logs under damage: corruption is an error naming its offset, a torn tail (a cut
write, a zero-filled tail) is not, appending never cuts a valid record, ``recover`` keeps
every valid record. Property tests with hypothesis, then one regression test per probe."""

import dataclasses
import re
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drivers.errors import FrameLogError
from drivers.framelog import FrameLogReader, FrameLogWriter, recover, scan, write_frames

N = 5
_SETTINGS = settings(
    max_examples=150,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)


@pytest.fixture(scope="module")
def original(real_frames, tmp_path_factory):
    """A 5-frame log: its bytes, its frames and each record's exact bytes."""
    frames = [dataclasses.replace(f, t_s=float(i)) for i, f in enumerate(real_frames[40:45])]
    p = tmp_path_factory.mktemp("orig") / "o.tmflog"
    write_frames(p, frames, metadata={"k": 12345})
    data = p.read_bytes()
    records, pos = [], 12 + struct.unpack_from("<I", data, 8)[0]
    while pos < len(data):
        (n,) = struct.unpack_from("<I", data, pos)
        records.append(data[pos : pos + 8 + n])
        pos += 8 + n
    assert len(records) == N
    return data, frames, records


def _key(f):
    return (f.t_s, f.measurement_num)


damage_op = st.one_of(
    st.tuples(st.just("flip"), st.floats(0, 1, exclude_max=True), st.integers(0, 7)),
    st.tuples(st.just("set"), st.floats(0, 1, exclude_max=True), st.binary(min_size=1, max_size=6)),
    st.tuples(st.just("insert"), st.floats(0, 1), st.binary(min_size=1, max_size=6)),
    st.tuples(st.just("delete"), st.floats(0, 1, exclude_max=True), st.integers(1, 40)),
    st.tuples(st.just("truncate"), st.floats(0, 1), st.just(0)),
    st.tuples(st.just("zero_tail"), st.floats(0, 1), st.just(0)),
    st.tuples(st.just("zero_append"), st.integers(1, 5000), st.just(0)),
)


def _damage(data: bytes, ops) -> bytes:
    b = bytearray(data)
    for op, where, arg in ops:
        if op == "zero_append":
            b += bytes(where)
            continue
        if not b:
            continue
        i = min(int(where * len(b)), len(b) - 1)
        if op == "flip":
            b[i] ^= 1 << arg
        elif op == "set":
            b[i : i + len(arg)] = arg[: len(b) - i]
        elif op == "insert":
            b[i:i] = arg
        elif op == "delete":
            del b[i : i + arg]
        elif op == "truncate":
            del b[i:]
        elif op == "zero_tail":
            b[i:] = bytes(len(b) - i)
    return bytes(b)


def _present(data: bytes, records) -> list[int]:
    """Indices of the original records whose exact bytes are still in ``data``."""
    return [k for k, r in enumerate(records) if data.find(r, 12) >= 0]


@_SETTINGS
@given(ops=st.lists(damage_op, min_size=1, max_size=4))
def test_damage_is_an_error_naming_an_offset_or_every_valid_record_is_read(original, tmp_path, ops):
    data, frames, records = original
    bad = _damage(data, ops)
    p = tmp_path / "d.tmflog"
    p.write_bytes(bad)
    try:
        got = FrameLogReader(p).read_all()
    except FrameLogError as err:
        assert re.search(r"at byte \d+", str(err)), str(err)
        return
    keys = [_key(g) for g in got]
    by_key = {_key(f): f for f in frames}
    for g in got:  # nothing but real records comes out
        assert _key(g) in by_key and g.same_measurement(by_key[_key(g)])
    for k in _present(bad, records):
        assert _key(frames[k]) in keys


@_SETTINGS
@given(ops=st.lists(damage_op, min_size=1, max_size=4))
def test_appending_never_removes_a_valid_record(original, real_frames, tmp_path, ops):
    data, frames, records = original
    bad = _damage(data, ops)
    p = tmp_path / "a.tmflog"
    p.write_bytes(bad)
    before = _present(bad, records)
    extra = dataclasses.replace(real_frames[0], t_s=99.0)
    try:
        w = FrameLogWriter(p)
    except FrameLogError as err:
        assert p.read_bytes() == bad  # refused, and nothing touched
        assert re.search(r"at byte \d+", str(err)), str(err)
        return
    with w:
        w.write(extra)
    after = p.read_bytes()
    assert _present(after, records) == before
    got = FrameLogReader(p).read_all()
    assert _key(got[-1]) == (99.0, extra.measurement_num)
    assert {_key(frames[k]) for k in before} <= {_key(g) for g in got}


@_SETTINGS
@given(ops=st.lists(damage_op, min_size=1, max_size=4))
def test_recover_keeps_every_valid_record(original, tmp_path, ops):
    data, frames, records = original
    bad = _damage(data, ops)
    src, dst = tmp_path / "s.tmflog", tmp_path / "r.tmflog"
    dst.unlink(missing_ok=True)
    src.write_bytes(bad)
    report = recover(src, dst)
    assert src.read_bytes() == bad
    got = FrameLogReader(dst).read_all()
    assert report.frames == len(got)
    keys = {_key(g) for g in got}
    for k in _present(bad, records):
        assert _key(frames[k]) in keys


# -- regression tests, one per probe of issue 12 ----------------------------------------
def _offsets(data: bytes) -> list[int]:
    pos, out = 12 + struct.unpack_from("<I", data, 8)[0], []
    while pos < len(data):
        out.append(pos)
        pos += 8 + struct.unpack_from("<I", data, pos)[0]
    return out


@pytest.mark.parametrize("bit", [0, 5, 13, 20, 31])
def test_a_flipped_length_bit_mid_file_is_an_error_and_no_writer_cuts_it(original, tmp_path, bit):
    data, _, _ = original
    at = _offsets(data)[1]
    bad = bytearray(data)
    bad[at + bit // 8] ^= 1 << (bit % 8)
    p = tmp_path / "f.tmflog"
    p.write_bytes(bytes(bad))
    with pytest.raises(FrameLogError, match=f"corrupt record at byte {at} "):
        FrameLogReader(p).read_all()
    with pytest.raises(FrameLogError, match=f"corrupt record at byte {at} "):
        FrameLogWriter(p)
    assert p.read_bytes() == bytes(bad)
    report = recover(p, tmp_path / "r.tmflog")
    got = FrameLogReader(tmp_path / "r.tmflog").read_all()
    assert [g.t_s for g in got] == [0.0, 2.0, 3.0, 4.0] and report.frames == 4
    assert (
        report.skipped[0][0] == at and FrameLogReader(tmp_path / "r.tmflog").metadata["k"] == 12345
    )


@pytest.mark.parametrize("zeros", [8, 100, 4096, 1 << 20])
def test_a_zero_filled_tail_is_a_torn_tail(original, real_frames, tmp_path, zeros):
    data, _, _ = original
    p = tmp_path / "z.tmflog"
    p.write_bytes(data + bytes(zeros))
    r = FrameLogReader(p)
    assert len(r.read_all()) == N and r.torn_tail and r.torn_at == len(data)
    last = _offsets(data)[-1]  # power loss inside the last record: its bytes are zeros
    p.write_bytes(data[: last + 20] + bytes(len(data) - last - 20))
    r = FrameLogReader(p)
    assert len(r.read_all()) == N - 1 and r.torn_tail and r.torn_at == last
    with FrameLogWriter(p) as w:  # appending cuts only the zeros
        w.write(real_frames[0])
    assert len(FrameLogReader(p).read_all()) == N


def test_zeros_in_the_middle_are_corruption(original, tmp_path):
    data, _, _ = original
    at = _offsets(data)[2]
    p = tmp_path / "m.tmflog"
    p.write_bytes(data[:at] + bytes(64) + data[at:])
    with pytest.raises(
        FrameLogError, match=f"corrupt record at byte {at} .*follows at byte {at + 64}"
    ):
        FrameLogReader(p).read_all()


def test_counts_above_24_bits_are_refused_at_write_time(real_frames, tmp_path):
    h = real_frames[0].histograms.copy()
    h[4, 17] = (1 << 24) + 7
    frame = dataclasses.replace(real_frames[0], histograms=h)
    p = tmp_path / "c.tmflog"
    with FrameLogWriter(p) as w:
        w.write(real_frames[1])
        with pytest.raises(
            FrameLogError, match=r"histograms\[4, 17\] = 16777223 exceeds the 24-bit"
        ):
            w.write(frame)
        ref = real_frames[0].reference.copy()
        ref[0] = 0xFFFFFFFF
        with pytest.raises(FrameLogError, match=r"reference\[0\]"):
            w.write(dataclasses.replace(real_frames[0], reference=ref))
        h[4, 17] = (1 << 24) - 1  # the largest count the sensor sends is kept whole
        w.write(dataclasses.replace(real_frames[0], histograms=h))
    got = FrameLogReader(p).read_all()
    assert len(got) == 2 and got[1].histograms[4, 17] == (1 << 24) - 1


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("temperature_c", 40000),
        ("temperature_c", -40000),
        ("measurement_num", 256),
        ("systick", -1),
        ("n_valid", 300),
        ("i2c_address", 1000),
        ("temperature_c", 21.5),
    ],
)
def test_fields_that_do_not_fit_are_the_projects_error(real_frames, tmp_path, field, value):
    frame = dataclasses.replace(real_frames[0], **{field: value})
    with FrameLogWriter(tmp_path / "t.tmflog") as w, pytest.raises(FrameLogError, match=field):
        w.write(frame)
    assert FrameLogReader(tmp_path / "t.tmflog").read_all() == []  # nothing half-written


def test_a_valid_crc_with_undecodable_content_names_the_offset(original, tmp_path):
    import zlib

    data, _, _ = original
    junk = zlib.compress(b"not a frame body")
    rec = struct.pack("<II", len(junk), zlib.crc32(junk)) + junk
    p = tmp_path / "u.tmflog"
    p.write_bytes(data + rec)
    with pytest.raises(FrameLogError, match=f"bad record at byte {len(data)}"):
        FrameLogReader(p).read_all()
    report = recover(p, tmp_path / "r.tmflog")
    assert report.frames == N and report.skipped == ((len(data), len(data) + len(rec)),)


def test_recover_a_log_with_a_broken_header(original, tmp_path):
    data, _, _ = original
    p = tmp_path / "h.tmflog"
    p.write_bytes(b"XXXXXXXX" + data[8:])
    with pytest.raises(FrameLogError, match="bad magic at byte 0"):
        FrameLogReader(p)
    report = recover(p, tmp_path / "r.tmflog")
    assert report.header_damaged and report.frames == N
    with pytest.raises(FrameLogError, match="exists"):
        recover(p, tmp_path / "r.tmflog")


def test_scan_reports_records_and_torn_tail(original, tmp_path):
    data, _, _ = original
    p = tmp_path / "s.tmflog"
    p.write_bytes(data[:-5])
    info = scan(p)
    assert info.torn_tail and info.records == N - 1 and info.good_end == _offsets(data)[-1]
