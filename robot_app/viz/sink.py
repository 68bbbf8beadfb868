"""``RerunSink``: a ``SessionSink`` that draws the session in rerun, in a process of its own.

The robot's process never imports rerun. Each ``SessionSink`` call takes out of its
arguments the little the view shows (``robot_app.viz.prepare``), encodes it as one
message (``robot_app.viz.wire``: a JSON header and raw numpy bytes, no pickle) and hands
it to the outbox (``robot_app.viz.outbox``), which writes it to the view process's pipe
from the caller's thread only if it fits at once (no sender thread to compete with the
loop for the interpreter lock). The view process (``robot_app.viz.child``, started with
multiprocessing's "spawn" context, at a lower priority than this one) draws it with
rerun: drawing, rerun's conversions and its encoding use another interpreter and,
where there is one, another core than the control loop.

Frames, detections, decisions and poses are droppable: when ``max_pending`` of them
wait unread, new ones are dropped and counted (``dropped``), so a slow view never holds
up the robot; with ``when_full="wait"`` (a headless simulation or replay) the caller
waits instead and the recording is complete. ``start``, ``event``, ``model`` and
``close`` are never dropped while the view process runs (they wait in the outbox's
backlog). If it dies, one warning is logged, everything after is dropped and counted,
and the caller never waits. ``close`` sends what is left, lets the view process close
the recording (a saved ``.rrd`` gets its footer) and waits at most ``timeout_s`` for
it, then terminates it.

Only the histogram sensor's histograms go to the view process, at most once per
``histogram_interval_s`` of sensor time, with the model's component means and
pre-processing settings once per model; poses at most once per ``pose_interval_s``
(the last one of a run always), and the policy's local map (``local_map``: its located
deviations with their kind and age, robot frame) as often, at the same times: it is
drawn under the robot, with the path check's zones (``geometry.path_zones``, from the
session's policy config, sent once with ``start``).
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import signal
import threading
import time
from typing import Any

import numpy as np

from drivers.errors import ConfigError
from robot_app.records import Decision, Detection, Event
from robot_app.viz import child
from robot_app.viz.outbox import Outbox
from robot_app.viz.prepare import map_arrays, model_summary, model_view, path_check, sensor_dicts
from robot_app.viz.spec import RerunSpec
from robot_app.viz.wire import FROM_VIEW, ViewMessageError, decode, encode

log = logging.getLogger(__name__)

DROPPABLE = ("frame", "detection", "decision", "pose", "local_map")
KINDS = ("start", "frame", "detection", "decision", "event", "pose", "model", "local_map")

__all__ = ["DROPPABLE", "RerunSink", "model_summary", "sensor_dicts"]


class RerunSink:
    """A ``SessionSink`` that logs to rerun from a view process (module docstring).

    Parameters
    ----------
    spec : RerunSpec or None
        Where the recording goes (``parse_rerun_spec``). None: a memory recording in
        the view process (nothing is kept; tests of the plumbing).
    app_id : str
        The rerun application id.
    recording_id : str or None
        The recording's id (None: rerun picks one).
    histogram_sensor : str or None
        The sensor whose nine zone histograms are drawn; None: ``"centre"`` if there is
        one, else the first.
    max_pending : int
        Droppable items allowed to wait unread by the view process before new ones are
        dropped (or waited for); the pipe's size (1 MB where allowed) bounds them too.
    when_full : "drop" or "wait"
        What a call does when ``max_pending`` items wait: ``"drop"`` (the robot, or any
        run paced by the wall clock: never wait for the view) or ``"wait"`` (a headless
        simulation or replay that runs as fast as it can: the recording is complete, and
        the run goes at the view's pace).
    histogram_interval_s : float
        The chosen sensor's 18 histograms are drawn for at most one frame in this much
        sensor time (0: every frame); they are the view's largest cost.
    pose_interval_s : float
        The robot and its zones are redrawn at most this often (session time); the
        last pose of a run is always drawn.
    start_timeout_s : float
        How long the view process may take to start and open the recording.
    priority : "idle", "batch" or None
        The view process's scheduling (``robot_app.viz.child._lower``): ``"idle"`` only
        CPU time nothing else wants, ``"batch"`` a small share (nice 10) that never
        preempts the loop; None: ``"idle"`` with ``when_full="drop"``, else ``"batch"``.
    stall_timeout_s : float
        With ``when_full="wait"``: a call that waited this long for the view process
        to take anything gives up on the view (as if it had died) and the run goes on.

    Counters: ``dropped`` (per kind, what never reached the view), ``errors`` (items
    that could not be encoded here or drawn there; the view process reports its count
    at ``close``), ``child_cpu_s`` and ``child_wall_s`` (the view process's CPU and
    wall time, after ``close``; None if it did not report).

    Raises ``ConfigError`` when the recording cannot be opened (``--rerun`` named in the
    message) or the view process does not start.
    """

    def __init__(
        self,
        spec: RerunSpec | None,
        *,
        app_id: str = "robot-app",
        recording_id: str | None = None,
        histogram_sensor: str | None = None,
        max_pending: int = 64,
        pose_interval_s: float = 0.1,
        histogram_interval_s: float = 0.5,
        when_full: str = "drop",
        start_timeout_s: float = 60.0,
        stall_timeout_s: float = 30.0,
        priority: str | None = None,
    ) -> None:
        if when_full not in ("drop", "wait"):
            raise ConfigError(f"RerunSink: when_full must be 'drop' or 'wait', got {when_full!r}")
        if int(max_pending) < 1:
            raise ConfigError(f"RerunSink: max_pending must be >= 1, got {max_pending!r}")
        self.spec = spec
        self.when_full = when_full
        if priority is None:
            # the robot: only CPU time the loop does not want; a headless run waits for
            # the view, which then needs a share of its own
            priority = "idle" if when_full == "drop" else "batch"
        if priority not in ("idle", "batch"):
            raise ConfigError(f"RerunSink: priority must be 'idle' or 'batch', got {priority!r}")
        self.priority = priority
        self.max_pending = int(max_pending)
        self.histogram_interval_s = float(histogram_interval_s)
        self.pose_interval_s = float(pose_interval_s)
        self.stall_timeout_s = float(stall_timeout_s)
        self.histogram_sensor = histogram_sensor
        self.dropped = dict.fromkeys(KINDS, 0)
        self.errors = 0
        self.child_cpu_s: float | None = None
        self.child_wall_s: float | None = None
        self.incomplete: str | None = None  # after close: why a saved recording lacks things
        self._error_kinds: set[str] = set()
        self._closed = False
        self._puts = 0
        # what the robot's side keeps to send only what the view needs
        self._thr: dict[str, float] = {}
        self._hist_t_s = -math.inf
        self._hist_frame: Any = None
        self._hist_id = 0
        self._model_sent: dict[str, Any] = {}
        self._pose_t_s = -math.inf
        self._pose_later: tuple[float, Any] | None = None
        self._map_t_s = -math.inf
        self._map_later: tuple[float, Any] | None = None
        self._map_ttl_s: dict[str, float] = {}
        self._closed_reply: dict[str, Any] | None = None
        self._start_child(spec, app_id, recording_id, float(start_timeout_s))
        self._out = Outbox(
            self._conn,
            max_pending=self.max_pending,
            when_full=when_full,
            stall_timeout_s=self.stall_timeout_s,
            on_dead=self._died,
            alive=self._proc.is_alive,
        )

    # -- the view process ------------------------------------------------------------
    def _start_child(self, spec, app_id, recording_id, timeout_s: float) -> None:
        ctx = mp.get_context("spawn")
        their_in, self._conn = ctx.Pipe(duplex=False)  # to the view process
        self._replies, their_out = ctx.Pipe(duplex=False)  # from it
        self._proc = ctx.Process(
            target=child.main, args=(their_in, their_out), name="rerun-view", daemon=True
        )
        # the child inherits SIGINT ignored from its first instruction (it also ignores
        # it itself): Ctrl-C is the robot's, which stops the motors, then closes the view
        main = threading.current_thread() is threading.main_thread()
        prev = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
        try:
            self._proc.start()
        finally:
            if main:
                signal.signal(signal.SIGINT, prev)
        their_in.close()  # only the child holds its ends: its death closes the pipes
        their_out.close()
        where = f"--rerun {spec}" if spec is not None else "rerun view"
        spec_d = None
        if spec is not None:
            spec_d = {"mode": spec.mode, "url": spec.url, "path": spec.path}
        try:
            self._conn.send_bytes(
                encode(
                    "open",
                    {
                        "spec": spec_d,
                        "app_id": app_id,
                        "recording_id": recording_id,
                        "priority": self.priority,
                    },
                )
            )
            reply = self._wait_reply(timeout_s)
        except (OSError, EOFError, ViewMessageError) as err:
            code = self._proc.exitcode
            self._kill_child()
            raise ConfigError(
                f"{where}: the view process did not start (exit code {code}: "
                f"{type(err).__name__}; it is started with multiprocessing's 'spawn', which "
                "imports the main script again: a script that makes a RerunSink needs an "
                '`if __name__ == "__main__":` guard)'
            ) from err
        if reply is None:
            code = self._proc.exitcode
            self._kill_child()
            what = f"exit code {code}" if code is not None else f"no answer in {timeout_s:g} s"
            raise ConfigError(
                f"{where}: the view process did not start ({what}; it is started with "
                "multiprocessing's 'spawn', which imports the main script again: a script "
                'that makes a RerunSink needs an `if __name__ == "__main__":` guard)'
            )
        if reply.kind == "failed":
            self._kill_child()
            raise ConfigError(f"{where}: {reply.fields.get('message')}")
        if reply.kind != "ready":
            self._kill_child()
            raise ConfigError(f"{where}: the view process answered {reply.kind!r}, not 'ready'")

    def _wait_reply(self, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            if self._replies.poll(min(left, 0.2)):
                return decode(self._replies.recv_bytes(), FROM_VIEW)
            if not self._proc.is_alive() and not self._replies.poll(0):
                return None

    def _kill_child(self, wait_s: float = 1.0) -> None:
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(wait_s)
        if self._proc.is_alive():
            self._proc.kill()  # a stopped (SIGSTOP) process ignores SIGTERM, not this
            self._proc.join(30.0)  # it dies; reaping it may take a loaded machine a while

    @property
    def pid(self) -> int | None:
        """The view process's id."""
        return self._proc.pid

    # -- the pipe ------------------------------------------------------------------
    def _put(
        self,
        kind: str,
        fields: dict[str, Any],
        arrays: dict[str, Any] | None = None,
        deadline: float | None = None,
    ) -> None:
        """Encode one message and hand it to the outbox (the caller's thread: the control
        loop); what it refuses is counted in ``dropped``."""
        if self._closed and kind != "close":
            return
        try:
            data = encode(kind, fields, arrays)
        except Exception as err:
            self._error(kind, err)
            return
        if not self._out.put(data, kind in DROPPABLE, deadline=deadline):
            if kind in self.dropped:
                self.dropped[kind] += 1
        self._puts += 1
        if self._puts % 64 == 0:
            self._read_replies()

    def _died(self, err: BaseException | None) -> None:
        code = self._proc.exitcode
        log.warning(
            "rerun view: the view process stopped (%s%s); the robot carries on, the view's "
            "items from now on are dropped and counted",
            f"exit code {code}" if code is not None else "no exit code yet",
            f": {err}" if err else "",
        )

    def _read_replies(self, wait_s: float = 0.0) -> None:
        """Handle the view process's replies; wait up to ``wait_s`` in all for more."""
        deadline = time.monotonic() + wait_s
        try:
            while self._closed_reply is None and self._replies.poll(
                max(0.0, deadline - time.monotonic())
            ):
                self._on_reply(decode(self._replies.recv_bytes(), FROM_VIEW))
        except (OSError, EOFError) as err:  # the view process is gone
            if self._closed_reply is None:
                self._out.mark_dead(err)
        except ViewMessageError as err:
            self._error("reply", err)

    def _on_reply(self, msg) -> None:
        if msg.kind == "error":
            what = msg.fields.get("what")
            log.warning(
                "rerun view: drawing a %s failed (further ones not shown): %s",
                what,
                msg.fields.get("message"),
            )
            log.debug("rerun view process: %s", msg.fields.get("traceback"))
        elif msg.kind == "closed":
            self._closed_reply = dict(msg.fields)

    def _error(self, kind: str, err: BaseException) -> None:
        self.errors += 1
        if kind not in self._error_kinds:
            self._error_kinds.add(kind)
            log.warning(
                "rerun view: drawing a %s failed (further ones not shown): %s: %s",
                kind,
                type(err).__name__,
                err,
            )

    # -- the SessionSink interface ---------------------------------------------------
    def start(self, info: dict[str, Any]) -> None:
        try:
            sensors = sensor_dicts(info)
            names = [s["name"] for s in sensors]
            hist = self.histogram_sensor
            if hist is None and names:
                hist = "centre" if "centre" in names else names[0]
            if hist is not None and hist not in names:
                log.warning("rerun view: no sensor %r for the histograms; have %s", hist, names)
                hist = names[0] if names else None
            self.histogram_sensor = hist
            fields = {
                "mode": str(info.get("mode", "?")),
                "sensors": sensors,
                "histogram_sensor": hist,
                "world": _world_doc(info.get("world")),
                "robot_radius_m": info.get("robot_radius_m"),
                "path_check": path_check(info),
            }
            self._map_ttl_s = dict((fields["path_check"] or {}).get("ttl_s") or {})
        except Exception as err:
            self._error("start", err)
            return
        self._put("start", fields)

    def frame(self, seq: int, frame: Any) -> None:
        try:
            t_s = float(frame.t_s)
            fields = {"seq": int(seq), "t_s": t_s, "sensor": str(frame.sensor), "hist_id": None}
            arrays = {"distances": np.asarray(frame.distances_mm)}
            if frame.sensor == self.histogram_sensor and self._histograms_due(t_s):
                self._hist_id += 1
                self._hist_frame = frame
                fields["hist_id"] = self._hist_id
                arrays["histograms"] = np.asarray(frame.histograms)
        except Exception as err:
            self._error("frame", err)
            return
        self._put("frame", fields, arrays)

    def _histograms_due(self, t_s: float) -> bool:
        if t_s - self._hist_t_s < self.histogram_interval_s and t_s >= self._hist_t_s:
            return False
        self._hist_t_s = t_s
        return True

    def detection(self, det: Detection, frame: Any, model: Any) -> None:
        try:
            name = det.sensor
            fpr = getattr(model, "target_fpr", None)
            if fpr is not None:
                self._thr[name] = 1.0 - float(fpr)
            hist_id = None
            if frame is not None and frame is self._hist_frame:
                hist_id = self._hist_id
                if self._model_sent.get(name) is not model:
                    self._send_model_view(name, model)
            fields = {
                "sensor": str(name),
                "t_s": float(det.t_s),
                "seq": int(det.seq),
                "probability": float(det.probability),
                "range_m": None if det.range_m is None else float(det.range_m),
                "thr": self._thr.get(name, 0.95),
                "hist_id": hist_id,
            }
            arrays = {"zone_probability": np.asarray(det.zone_probability, np.float64)}
        except Exception as err:
            self._error("detection", err)
            return
        self._put("detection", fields, arrays)

    def _send_model_view(self, sensor: str, model: Any) -> None:
        self._model_sent[sensor] = model
        mv = model_view(model)
        if mv is not None:
            fields, means = mv
            self._put("model_view", {"sensor": sensor, **fields}, {"means": means})

    def decision(self, dec: Decision) -> None:
        try:
            cmd = dec.command
            pose = None if dec.pose is None else [float(v) for v in dec.pose]
            fields = {
                "t_s": float(dec.t_s),
                "seq": int(dec.seq),
                "v_mps": float(cmd.v_mps),
                "omega_radps": float(cmd.omega_radps),
                "state": str(cmd.state),
                "pose": pose,
            }
        except Exception as err:
            self._error("decision", err)
            return
        self._put("decision", fields)

    def event(self, ev: Event) -> None:
        try:
            data = ev.data or {}
            state = data.get("state") or data.get("to")
            fields = {
                "t_s": float(ev.t_s),
                "kind": str(ev.kind),
                "message": str(ev.message),
                "state": state if isinstance(state, str) else None,
            }
        except Exception as err:
            self._error("event", err)
            return
        self._put("event", fields)

    def pose(self, t_s: float, pose: tuple[float, float, float]) -> None:
        try:
            t = float(t_s)
            p = [float(v) for v in pose]
        except Exception as err:
            self._error("pose", err)
            return
        if t - self._pose_t_s < self.pose_interval_s:
            self._pose_later = (t, p)  # drawn with the next one due, or at close
            return
        self._send_pose(t, p)

    def _send_pose(self, t: float, p: list[float]) -> None:
        self._pose_later = None
        self._pose_t_s = t
        self._put("pose", {"t_s": t, "pose": p})

    def local_map(self, t_s: float, read: Any) -> None:
        """The policy's local map at ``t_s``: ``read()`` gives ``(x, y, kinds, age_s)``
        in the robot frame (``LocalMap.in_robot_frame``); it is called only when a map
        is due (at most once per ``pose_interval_s``, on the same schedule as poses, so
        the points are drawn with the pose they were read at)."""
        try:
            t = float(t_s)
        except Exception as err:
            self._error("local_map", err)
            return
        if t - self._map_t_s < self.pose_interval_s:
            self._map_later = (t, read)  # drawn with the next one due, or at close
            return
        self._send_map(t, read)

    def _send_map(self, t: float, read: Any) -> None:
        self._map_later = None
        self._map_t_s = t
        try:
            arrays = map_arrays(*read(), self._map_ttl_s)
        except Exception as err:
            self._error("local_map", err)
            return
        self._put("local_map", {"t_s": t}, arrays)

    def model(self, sensor: str, model: Any, summary: dict[str, Any]) -> None:
        try:
            info = model_summary(model, summary)
            if info["target_fpr"] is not None:
                self._thr[sensor] = 1.0 - float(info["target_fpr"])
        except Exception as err:
            self._error("model", err)
            return
        self._put("model", {"sensor": str(sensor), "info": info})

    def close(self, timeout_s: float = 10.0) -> None:
        """Send what is left and let the view process close the recording, waiting at
        most about ``timeout_s``; then stop the view process in any case."""
        if self._closed:
            return
        deadline = time.monotonic() + float(timeout_s)
        if self._pose_later is not None:
            self._send_pose(*self._pose_later)
        if self._map_later is not None:
            self._send_map(*self._map_later)
        self._closed = True
        self._put(
            "close",
            {"dropped": dict(self.dropped), "flush_s": max(1.0, 0.8 * float(timeout_s))},
            deadline=deadline,
        )
        if not self._out.dead:
            self._read_replies(max(0.0, deadline - time.monotonic()))
            if self._closed_reply is None:
                log.warning(
                    "rerun view: %.0f s were not enough to draw what was queued (%d items "
                    "not sent); stopping the view process",
                    timeout_s,
                    self._out.backlog,
                )
        r = self._closed_reply or {}
        self.errors += int(r.get("errors", 0))
        self.child_cpu_s = r.get("cpu_s")
        self.child_wall_s = r.get("wall_s")
        saving = self.spec is not None and self.spec.mode == "save"
        if r and not r.get("flushed", True):
            where = (
                f"write everything to {self.spec.path}: the recording may be incomplete"
                if saving
                else "deliver everything to the viewer"
            )
            log.warning("rerun view: could not %s", where)
            if saving:
                self.incomplete = f"could not write everything to {self.spec.path}"
        elif saving and not r:
            self.incomplete = f"{self.spec.path} was not closed by the view process" + (
                " (it had stopped)" if self._out.dead else ""
            )
        # after its reply it exits by itself (rerun's shutdown: seconds on a loaded
        # machine), so it gets what is left of the time; without one, 2 s
        left = max(0.0, deadline - time.monotonic())
        self._proc.join(left if self._closed_reply is not None else min(2.0, left))
        self._kill_child()
        for c in (self._conn, self._replies):
            try:
                c.close()
            except OSError:
                pass
        n = sum(self.dropped.values())
        if n:
            why = "(the view process had stopped)" if self._out.dead else "to keep up"
            log.warning("rerun view: dropped %d items %s (%s)", n, why, self.dropped)
        if self.child_cpu_s is not None and self.child_wall_s:
            log.info(
                "rerun view process: %.2f s CPU in %.1f s (%.1f%% of a core)",
                self.child_cpu_s,
                self.child_wall_s,
                100.0 * self.child_cpu_s / self.child_wall_s,
            )

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _world_doc(world: Any) -> dict[str, Any] | None:
    """A world as the view process rebuilds it: ``World.to_dict()`` (round-trips through
    ``load_world_dict``), where it came from, and the folder its mesh files are in."""
    if world is None:
        return None
    return {"doc": world.to_dict(), "where": str(world.source), "base_dir": world.base_dir}
