"""Benchmark: TMF8820 stream parsing throughput next to the real data rate of three sensors.

Run: ``python tests/benchmarks/bench_drivers.py``

The real rate: each frame is ~10.4 kB of text (30 #Raw lines + 1 #Obj, measured on the
real captures); a sensor delivers 2-4 frames/s (sensor-facts.md), so three sensors at the
top of that range send 3 x 4 x 10.4 kB/s. Measured: the pure parser on bytes, and the
whole device path (fake firmware -> pty -> pyserial -> TMF8820.read_frame).
"""

from __future__ import annotations

import time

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


if __name__ == "__main__":
    main()
