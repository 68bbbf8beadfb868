"""The rerun view's own process: its messages (encoding, refusals), and that the robot's
process neither imports rerun nor waits on, nor falls with, the view process."""

from __future__ import annotations

import json
import logging
import os
import signal
import struct
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from robot_app.records import Command, Decision, Detection, Event
from robot_app.viz import parse_rerun_spec
from robot_app.viz.wire import (
    FROM_VIEW,
    MAGIC,
    Message,
    ViewMessageError,
    decode,
    encode,
)
from tests.app.test_viz import _frame, _read, _values
from tests.conftest import synthetic_frames

ROOT = Path(__file__).resolve().parents[2]


# -- messages ---------------------------------------------------------------------------
# close() returns as soon as the view has drawn what was sent; the bound only matters on a
# loaded machine, where the default 10 s is a matter of timing
PATIENT_S = 300.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_messages_round_trip_exactly(seed):
    rng = np.random.default_rng(seed)
    arrays = {
        "h": rng.integers(0, 2**32 - 1, (9, 128), dtype=np.uint32),
        "d": rng.integers(0, 4000, 9).astype(np.uint16),
        "p": rng.random(9),
        "big_endian": rng.random((3, 4)).astype(">f8"),
        "strided": rng.random((6, 8))[::2, ::3],
        "empty": np.zeros((0, 5), np.float32),
        "flags": rng.random(9) > 0.5,
    }
    fields = {
        "sensor": "centre",
        "t_s": float(rng.random()),
        "seq": np.int64(seed + 7),  # numpy scalars become plain numbers
        "range_m": None,
        "nested": {"windows": [[13, 73]] * 9, "ok": True},
        "nan": float("nan"),
    }
    msg = decode(encode("frame", fields, arrays))
    assert isinstance(msg, Message) and msg.kind == "frame"
    assert msg.fields["seq"] == seed + 7 and msg.fields["nested"] == fields["nested"]
    assert msg.fields["range_m"] is None and np.isnan(msg.fields["nan"])
    assert list(msg.arrays) == list(arrays)
    for k, a in arrays.items():
        got = msg.arrays[k]
        assert got.shape == a.shape and np.array_equal(got, a), k
        assert got.dtype == a.dtype.newbyteorder("<") or got.dtype == a.dtype, k


def test_each_end_accepts_only_its_own_kinds():
    assert decode(encode("ready"), FROM_VIEW).kind == "ready"
    with pytest.raises(ViewMessageError, match="unknown kind 'ready'"):
        decode(encode("ready"))  # the view process takes no replies
    with pytest.raises(ViewMessageError, match="unknown kind 'frame'"):
        decode(encode("frame", {}), FROM_VIEW)
    with pytest.raises(ViewMessageError, match="unknown kind 'exec'"):
        encode("exec", {})


def _raw(header: dict, body: bytes = b"") -> bytes:
    h = json.dumps(header).encode()
    return struct.pack("<4sI", MAGIC, len(h)) + h + body


@pytest.mark.parametrize(
    ("data", "words"),
    [
        (b"", "shorter than its header"),
        (b"\x80\x04\x95" + b"\0" * 20, "bad magic"),  # a pickle is not a message
        (struct.pack("<4sI", MAGIC, 999) + b"{}", "does not fit"),
        (struct.pack("<4sI", MAGIC, 3) + b"{x}", "not JSON"),
        (_raw({"kind": "frame"}), "exactly kind, fields, arrays"),
        (_raw({"kind": "os.system", "fields": {}, "arrays": []}), "unknown kind"),
        (_raw({"kind": "frame", "fields": [], "arrays": []}), "fields must be an object"),
        (_raw({"kind": "frame", "fields": {}, "arrays": [["a", "|O", [1]]]}, b"\0" * 8), "dtype"),
        (_raw({"kind": "frame", "fields": {}, "arrays": [["a", "<f8", [-1]]]}), "bad array"),
        (
            _raw({"kind": "frame", "fields": {}, "arrays": [["a", "<f8", [2]]]}, b"\0" * 8),
            "needs 16",
        ),
        (_raw({"kind": "frame", "fields": {}, "arrays": []}, b"\0"), "1 bytes after"),
    ],
)
def test_bad_messages_are_refused_clearly(data, words):
    with pytest.raises(ViewMessageError, match="view message") as err:
        decode(data)
    assert words in str(err.value)


def test_only_plain_values_are_encoded():
    with pytest.raises(ViewMessageError, match="array 'x' has dtype object"):
        encode("frame", {}, {"x": np.array([object()])})
    with pytest.raises(ViewMessageError, match=r"'frame'.*not a plain value"):
        encode("frame", {"model": object()})


class _FakeConn:
    def __init__(self, messages):
        self.inbox = list(messages)
        self.sent = []

    def recv_bytes(self):
        if not self.inbox:
            raise EOFError
        return self.inbox.pop(0)

    def send_bytes(self, data):
        self.sent.append(decode(data, FROM_VIEW))


def test_the_view_process_refuses_bad_messages_and_draws_on(tmp_path):
    """The view process's loop (``serve``), run here on a fake pipe: garbage and unknown kinds are
    reported once each (what and why) and counted; the rest is still drawn."""
    from robot_app.viz import child

    path = tmp_path / "c.rrd"
    start = {"mode": "robot", "sensors": [{"name": "s", "position": [0.1, 0.0, 0.1],
             "yaw_deg": 0.0, "pitch_deg": 17.0, "roll_deg": 0.0, "range_m": 0.6}],
             "histogram_sensor": "s", "world": None}  # fmt: skip
    conn = _FakeConn(
        [
            encode("open", {"spec": {"mode": "save", "url": None, "path": str(path)}}),
            encode("start", start),
            b"\x80\x04\x95garbage",
            _raw({"kind": "exec", "fields": {}, "arrays": []}),
            b"more garbage",
            encode("frame", {"seq": 1}),  # a frame without its fields
            encode("event", {"t_s": 1.0, "kind": "info", "message": "still drawing"}),
            encode("close", {"dropped": {}}),
        ]
    )
    child.serve(conn)
    kinds = [m.kind for m in conn.sent]
    assert kinds == ["ready", "error", "error", "closed"]
    assert (
        conn.sent[1].fields["what"] == "message" and "bad magic" in conn.sent[1].fields["message"]
    )
    assert conn.sent[2].fields["what"] == "frame" and "KeyError" in conn.sent[2].fields["message"]
    assert conn.sent[3].fields["errors"] == 4 and conn.sent[3].fields["flushed"]
    texts = [t[0] for t in _values(_read(path), "/log", "TextLog:text")]
    assert "[info] still drawing" in texts


def test_the_view_process_wants_open_first_and_reports_a_bad_recording(tmp_path):
    from robot_app.viz import child

    conn = _FakeConn([encode("start", {})])
    child.serve(conn)
    assert conn.sent[0].kind == "failed" and "not 'open'" in conn.sent[0].fields["message"]
    conn = _FakeConn([encode("open", {"spec": {"mode": "bogus"}})])
    child.serve(conn)
    assert conn.sent[0].kind == "failed"


# -- the robot's process ----------------------------------------------------------------
def test_with_the_flag_the_robots_process_still_does_not_import_rerun(tmp_path):
    path = tmp_path / "p.rrd"
    code = f"""
import sys
from robot_app.records import Event
from robot_app.viz import RerunSink, parse_rerun_spec
with RerunSink(parse_rerun_spec({f"save={path}"!r})) as s:
    s.start({{"mode": "robot", "sensors": [{{"name": "a"}}], "world": None}})
    s.event(Event(0.5, "info", "from the robot's process"))
print("rerun" in sys.modules, any(m.startswith("rerun") for m in sys.modules), s.errors)
"""
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False", "False", "0"]
    texts = [t[0] for t in _values(_read(path), "/log", "TextLog:text")]
    assert "[info] from the robot's process" in texts


def _feed_everything(sink, n, rng):
    fr = _frame("centre", 0.0, synthetic_frames(1, rng)[0], rng)
    cmd = Command(0.1, 0.0, "driving", "x")
    for i in range(n):
        fr = _frame("centre", 0.25 * i, fr.histograms, rng)
        det = Detection("centre", fr.t_s, i, 0.1, False, np.full(9, 0.1), -1.0,
                        np.zeros(9), "m", 0.6)  # fmt: skip
        sink.frame(i, fr)
        sink.detection(det, fr, None)
        sink.decision(Decision(fr.t_s, i, "centre", cmd, {"centre": det}, pose=(0, 0, 0)))
        sink.pose(fr.t_s, (0.01 * i, 0.0, 0.0))
        if i % 50 == 0:
            sink.event(Event(fr.t_s, "info", f"e{i}"))


@pytest.mark.parametrize("when_full", ["drop", "wait"])
def test_a_dead_view_process_costs_the_robot_nothing(tmp_path, caplog, when_full):
    from robot_app.viz import RerunSink

    caplog.set_level(logging.WARNING, logger="robot_app.viz")
    sink = RerunSink(parse_rerun_spec(f"save={tmp_path / 'd.rrd'}"), max_pending=4,
                     when_full=when_full)  # fmt: skip
    sink.start({"mode": "robot", "sensors": [{"name": "centre"}], "world": None})
    os.kill(sink.pid, signal.SIGKILL)
    sink._proc.join(10)
    done = threading.Event()
    rng = np.random.default_rng(0)
    threading.Thread(target=lambda: (_feed_everything(sink, 400, rng), done.set()),
                     daemon=True).start()  # fmt: skip
    assert done.wait(60)  # every call returned, in wait mode too
    assert sink.dropped["frame"] > 390 and sink.dropped["detection"] > 390
    assert sink.dropped["event"] >= 7  # nothing reaches a dead view, and it is counted
    closer = threading.Thread(target=sink.close, kwargs={"timeout_s": 5.0}, daemon=True)
    closer.start()
    closer.join(30)
    assert not closer.is_alive() and not sink._proc.is_alive()
    stopped = [r for r in caplog.records if "the view process stopped" in r.message]
    assert len(stopped) == 1 and "exit code -9" in stopped[0].message


def test_a_stopped_view_process_does_not_hold_up_close(tmp_path):
    """A view process that hangs (here: SIGSTOP) is terminated once ``timeout_s`` is up."""
    from robot_app.viz import RerunSink

    sink = RerunSink(parse_rerun_spec(f"save={tmp_path / 'h.rrd'}"), max_pending=4)
    sink.start({"mode": "robot", "sensors": [{"name": "centre"}], "world": None})
    os.kill(sink.pid, signal.SIGSTOP)
    _feed_everything(sink, 300, np.random.default_rng(1))  # fills the pipe, then drops
    closer = threading.Thread(target=sink.close, kwargs={"timeout_s": 1.0}, daemon=True)
    closer.start()
    closer.join(30)
    assert not closer.is_alive() and not sink._proc.is_alive()
    assert sink.dropped["frame"] > 0 and sink.child_cpu_s is None


def test_sigint_is_the_robots_not_the_views(tmp_path):
    from robot_app.viz import RerunSink

    path = tmp_path / "i.rrd"
    # batch, not the robot's idle priority: under full load an idle view gets no CPU at all
    sink = RerunSink(parse_rerun_spec(f"save={path}"), priority="batch")
    sink.start({"mode": "robot", "sensors": [{"name": "centre"}], "world": None})
    os.kill(sink.pid, signal.SIGINT)
    sink.event(Event(1.0, "info", "after Ctrl-C"))
    sink.close(timeout_s=PATIENT_S)
    assert sink._proc.exitcode == 0 and sink.errors == 0 and sink.child_cpu_s is not None
    texts = [t[0] for t in _values(_read(path), "/log", "TextLog:text")]
    assert "[info] after Ctrl-C" in texts


@pytest.mark.slow
def test_a_simulated_run_goes_on_when_the_view_process_is_killed(tmp_path):
    """The real loop (headless, so the sink waits for the view when it is full): the
    view process is killed mid-run; the run ends normally and close returns."""
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim
    from robot_app.viz import RerunSink

    view = RerunSink(parse_rerun_spec(f"save={tmp_path / 'k.rrd'}"), when_full="wait",
                     max_pending=2)  # fmt: skip

    class Killer:
        n = 0

        def decision(self, dec):
            self.n += 1
            if self.n == 40:
                os.kill(view.pid, signal.SIGKILL)

        def __getattr__(self, name):
            return lambda *a, **k: None

    killer = Killer()
    s = run_sim(load_sim_config(ROOT / "configs/sim.yaml"), world_path=ROOT /
                "configs/worlds/default.yaml", seed=0, duration_s=10.0,
                log_dir=str(tmp_path / "logs"), rays_per_zone=16,
                sinks=[killer, view])  # fmt: skip
    assert s["reason"] == "duration" and s["exit_code"] == 0, s
    assert killer.n > 60 and not view._proc.is_alive()
    assert view.dropped["decision"] > 0


@pytest.mark.slow
def test_ctrl_c_stops_the_run_and_the_view_closes_its_recording(tmp_path):
    """``robot-app sim --rerun save=...`` and Ctrl-C at the terminal (SIGINT to the whole
    process group): exit 130, and the recording holds the interruption."""
    path = tmp_path / "c.rrd"
    p = subprocess.Popen(
        [sys.executable, "-m", "robot_app.cli", "sim", "--duration", "3000", "--rays", "16",
         "--log-dir", str(tmp_path / "logs"), "--rerun", f"save={path}"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    try:
        for line in p.stderr:
            if "fitting -> driving" in line:
                break
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
    assert p.returncode == 130, err
    texts = [t[0] for t in _values(_read(path), "/log", "TextLog:text")]
    assert any("-> stopped: interrupted" in t for t in texts), texts[-5:]


def test_a_script_without_the_main_guard_gets_a_clear_error(tmp_path):
    script = tmp_path / "noguard.py"
    spec = f"save={tmp_path / 'g.rrd'}"
    script.write_text(
        "import sys\n"
        f"sys.path.insert(0, {str(ROOT)!r})\n"
        "from robot_app.viz import RerunSink, parse_rerun_spec\n"
        f"RerunSink(parse_rerun_spec({spec!r}))\n"
    )
    out = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=120
    )
    assert out.returncode != 0
    assert "ConfigError: --rerun save=" in out.stderr
    assert 'needs an `if __name__ == "__main__":` guard' in out.stderr


def test_the_outbox_never_blocks_and_keeps_the_order():
    """On a real pipe nobody reads: at most ``max_pending`` droppable messages wait
    unread, the rest are refused at once; an undroppable one waits in the backlog and
    goes first (in order) once the reader makes room."""
    import multiprocessing as mp

    from robot_app.viz.outbox import Outbox

    reader, writer = mp.get_context("spawn").Pipe(duplex=False)
    deaths = []
    out = Outbox(writer, max_pending=3, when_full="drop", stall_timeout_s=1.0,
                 on_dead=deaths.append, alive=lambda: True)  # fmt: skip
    msgs = [encode("frame", {"i": i}) for i in range(6)]
    assert [out.put(m, True) for m in msgs[:5]] == [True, True, True, False, False]
    ev = encode("event", {"i": "e"})
    big = encode("frame", {}, {"h": np.zeros(out.capacity, np.uint8)})  # more than the pipe
    assert out.put(ev, False) is True and out.backlog == 0  # room in bytes: written
    assert out.put(big, True) is False  # 3 droppable unread
    assert [decode(reader.recv_bytes()).fields["i"] for _ in range(2)] == [0, 1]
    assert out.put(msgs[5], True) is True  # room again
    got = [decode(reader.recv_bytes()).fields["i"] for _ in range(3)]
    assert got == [2, "e", 5] and not reader.poll(0.05)
    reader.close()
    assert out.put(msgs[0], True) is False and out.dead and len(deaths) == 1  # EPIPE
    assert out.put(ev, False) is False and len(deaths) == 1

    reader, writer = mp.get_context("spawn").Pipe(duplex=False)
    out = Outbox(writer, max_pending=8, when_full="drop", stall_timeout_s=1.0,
                 on_dead=deaths.append, alive=lambda: True)  # fmt: skip
    n = out.capacity
    nearly_full = encode("frame", {"i": "big"}, {"h": np.zeros(int(n * 0.9), np.uint8)})
    ev = encode("event", {"i": "e"}, {"pad": np.zeros(int(n * 0.2), np.uint8)})
    assert out.put(nearly_full, True) is True
    assert out.put(ev, False) is True and out.backlog == 1  # kept, not written, not dropped
    assert out.put(msgs[1], True) is False  # never ahead of the backlog
    assert decode(reader.recv_bytes()).fields["i"] == "big"
    assert out.put(msgs[2], True) is True and out.backlog == 0
    assert [decode(reader.recv_bytes()).fields["i"] for _ in range(2)] == ["e", 2]
