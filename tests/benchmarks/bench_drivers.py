"""Benchmark: TMF8820 stream parsing throughput next to the real data rate of three sensors.

Run from the checkout root: ``python -m tests.benchmarks.bench_drivers``

The real rate: each frame is ~10.4 kB of text (30 #Raw lines + 1 #Obj, measured on the
real captures); a sensor delivers 2-4 frames/s (sensor-facts.md), so three sensors at the
top of that range send 3 x 4 x 10.4 kB/s. Measured: the pure parser on bytes, and the
whole device path (fake firmware -> pty -> pyserial -> TMF8820.read_frame).

Frame logs: reading a log (the baseline: decompress and parse every record) next to what
damage costs: deciding that 4 MB of zeros after the last record are a torn tail (a
byte-by-byte scan for a later valid record, numpy over every offset) and, as the plain
alternative, the same scan as a Python loop over offsets. Create 2: the stream parser's
frames/s next to the robot's 66.7 frames/s (one every 15 ms).
"""

from __future__ import annotations

import os
import tempfile
import time
import zlib
from pathlib import Path

from drivers.create2 import protocol as oi
from drivers.framelog import _MAX_PAYLOAD, _MIN_PAYLOAD, _REC, FrameLogReader, write_frames
from drivers.labjson import read_lab_json
from drivers.tmf8820.device import TMF8820
from drivers.tmf8820.fake import FakeTMF8820
from drivers.tmf8820.protocol import encode_stream, parse_stream
from robot_app.evaluation.datasets import plane_sweep_path


def main() -> None:
    frames = [c.frame for c in read_lab_json(plane_sweep_path())]
    data = encode_stream(frames * 5, startup=False)
    per_frame = len(data) / (len(frames) * 5)
    real_fps, real_bps = 3 * 4.0, 3 * 4.0 * per_frame
    best = float("inf")
    for _ in range(3):
        t = time.perf_counter()
        out, _ = parse_stream(data)
        best = min(best, time.perf_counter() - t)
    parse_fps, parse_bps = len(out) / best, len(data) / best

    n = 300
    with FakeTMF8820(frames, fps=None, loop=True) as fake, TMF8820(fake.port) as dev:
        dev.read_frame()
        t = time.perf_counter()
        for _ in range(n):
            dev.read_frame(timeout_s=2.0)
        dev_t = time.perf_counter() - t
    dev_fps = n / dev_t

    print(f"frame size on the wire: {per_frame / 1000:.1f} kB")
    print(f"{'path':<44}{'frames/s':>10}{'MB/s':>8}{'headroom':>10}")
    print(
        f"{'real data rate, three sensors at 4 frames/s':<44}{real_fps:>10.0f}{real_bps / 1e6:>8.3f}{'1.0x':>10}"
    )
    print(
        f"{'parser (bytes -> frames)':<44}{parse_fps:>10.0f}{parse_bps / 1e6:>8.2f}{parse_fps / real_fps:>9.0f}x"
    )
    print(
        f"{'device over a pty (fake -> pyserial -> Frame)':<44}{dev_fps:>10.0f}{dev_fps * per_frame / 1e6:>8.2f}{dev_fps / real_fps:>9.0f}x"
    )

    bench_framelog(frames)
    bench_create2_stream()


def _best(fn, repeat=3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _python_scan(data: bytes, start: int) -> int | None:
    """The plain alternative: every offset in a Python loop."""
    size = len(data)
    for q in range(start, size - _REC.size + 1):
        length, crc = _REC.unpack_from(data, q)
        if _MIN_PAYLOAD <= length <= _MAX_PAYLOAD and q + _REC.size + length <= size:
            if zlib.crc32(data[q + _REC.size : q + _REC.size + length]) == crc:
                return q
    return None


def bench_framelog(frames) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        p = Path(tmp) / "b.tmflog"
        write_frames(p, frames * 4)
        size = os.path.getsize(p)
        read_t = _best(lambda: FrameLogReader(p).read_all())
        zeros = 4 << 20
        torn = Path(tmp) / "t.tmflog"
        torn.write_bytes(p.read_bytes() + bytes(zeros))

        def read_torn():
            r = FrameLogReader(torn)
            r.read_all()
            assert r.torn_tail

        torn_t = _best(read_torn)
        data = bytes(zeros)
        py_t = _best(lambda: _python_scan(data, 0), repeat=1)
    n = len(frames) * 4
    print()
    print(f"frame log: {n} frames, {size / 1e6:.2f} MB")
    print(f"{'path':<52}{'seconds':>9}{'MB/s':>9}")
    print(f"{'read every record (baseline)':<52}{read_t:>9.3f}{size / read_t / 1e6:>9.1f}")
    scan_t = torn_t - read_t
    print(
        f"{'same log + 4 MB zero tail: torn-tail scan (numpy)':<52}{scan_t:>9.3f}{zeros / scan_t / 1e6:>9.1f}"
    )
    print(
        f"{'the 4 MB scan as a Python loop over offsets':<52}{py_t:>9.3f}{zeros / py_t / 1e6:>9.1f}"
    )
    print(f"numpy scan vs Python loop: {py_t / scan_t:.0f}x")


def bench_create2_stream() -> None:
    frames = [
        oi.encode_stream_frame({7: i % 16, 9: 0, 10: 0, 11: 1, 12: 0, 43: i, 44: -i})
        for i in range(20000)
    ]
    data = b"".join(frames)
    t = _best(lambda: oi.StreamParser().feed(data))
    real = 1 / oi.STREAM_PERIOD_S
    print()
    print(
        f"Create 2 stream parser: {len(frames) / t:,.0f} frames/s vs the robot's {real:.1f}/s "
        f"({len(frames) / t / real:,.0f}x headroom)"
    )


if __name__ == "__main__":
    main()
