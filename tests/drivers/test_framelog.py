import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from drivers.errors import FrameLogError
from drivers.framelog import FrameLogReader, FrameLogWriter, write_frames


def _same(a, b):
    return a.same_measurement(b) and a.t_s == b.t_s and a.sensor == b.sensor


def test_round_trip_is_bit_exact_and_compact(real_frames, tmp_path):
    p = tmp_path / "a.tmflog"
    write_frames(p, real_frames, metadata={"source": "plane sweep"})
    r = FrameLogReader(p)
    back = r.read_all()
    assert r.metadata == {"source": "plane sweep"} and not r.torn_tail
    assert len(back) == 159 and all(_same(a, b) for a, b in zip(real_frames, back, strict=True))
    assert os.path.getsize(p) / 159 < 3000  # vs 5.2 kB of raw uint32 arrays


def test_several_sensors_in_one_log(real_frames, tmp_path):
    import dataclasses

    frames = [dataclasses.replace(f, sensor=f"s{i % 3}") for i, f in enumerate(real_frames[:9])]
    write_frames(tmp_path / "m.tmflog", frames)
    assert [f.sensor for f in FrameLogReader(tmp_path / "m.tmflog")] == [f.sensor for f in frames]


def test_every_truncation_keeps_all_complete_frames(real_frames, tmp_path):
    p = tmp_path / "a.tmflog"
    write_frames(p, real_frames[:5])
    data = p.read_bytes()
    sizes = []
    for cut in range(len(data) - 1, 40, -97):
        p.write_bytes(data[:cut])
        r = FrameLogReader(p)
        got = r.read_all()
        sizes.append(len(got))
        assert all(_same(a, b) for a, b in zip(real_frames, got))
        assert r.torn_tail or cut == len(data)
    assert sizes[0] == 4 and sizes[-1] == 0


def test_appending_after_a_torn_tail_cuts_it_first(real_frames, tmp_path):
    p = tmp_path / "a.tmflog"
    write_frames(p, real_frames[:3])
    p.write_bytes(p.read_bytes()[:-10])
    with FrameLogWriter(p) as w:
        w.write(real_frames[3])
    got = FrameLogReader(p).read_all()
    assert [g.measurement_num for g in got] == [
        f.measurement_num for f in (real_frames[0], real_frames[1], real_frames[3])
    ]


def test_corruption_in_the_middle_is_an_error_naming_the_offset(real_frames, tmp_path):
    p = tmp_path / "a.tmflog"
    write_frames(p, real_frames[:4])
    data = bytearray(p.read_bytes())
    data[len(data) // 3] ^= 0xFF
    p.write_bytes(bytes(data))
    with pytest.raises(FrameLogError, match="corrupt record at byte"):
        FrameLogReader(p).read_all()


def test_not_a_log_and_missing(tmp_path):
    (tmp_path / "x").write_bytes(b"hello")
    with pytest.raises(FrameLogError, match="bad magic"):
        FrameLogReader(tmp_path / "x")
    with pytest.raises(FrameLogError, match="no such"):
        FrameLogReader(tmp_path / "nope")
    write_frames(tmp_path / "y", [])
    with pytest.raises(FrameLogError, match="exists"):
        write_frames(tmp_path / "y", [])


def test_kill_9_while_writing_loses_at_most_one_frame(tmp_path):
    p = tmp_path / "k.tmflog"
    script = textwrap.dedent(
        f"""
        import sys
        from drivers.labjson import read_lab_json
        from drivers.framelog import FrameLogWriter
        from robot_app.evaluation.datasets import plane_sweep_path
        frames = [c.frame for c in read_lab_json(plane_sweep_path())]
        with FrameLogWriter({str(p)!r}) as w:
            i = 0
            while True:
                w.write(frames[i % len(frames)])
                i += 1
                if i == 50:
                    print("ready", flush=True)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    r = FrameLogReader(p)
    got = r.read_all()
    assert len(got) >= 50
    assert all(g.histograms.shape == (9, 128) for g in got)
