"""``RerunSink``: a ``SessionSink`` that draws the session in rerun, off the control loop.

Every ``SessionSink`` call only puts its arguments on a queue (about a microsecond); one
worker thread turns them into rerun calls. Frames, detections, decisions and poses are
droppable: when ``max_pending`` of them wait, new ones are dropped and counted
(``dropped``), so a slow viewer or disk never holds up the robot; with
``when_full="wait"`` (a headless simulation or replay) the caller waits instead.
``start``, ``event``, ``model`` and ``close`` are never dropped. ``close`` drains the
queue, then closes the recording (a saved ``.rrd`` gets its footer).

Timelines: ``t_s`` (duration: the frame's sensor time, the session clock) and ``seq``
(the frame sequence number; events and poses carry the latest one).
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import rerun as rr

from drivers.errors import ConfigError
from drivers.tmf8820.zones import as_image
from robot_app.detection import ambient_level, preprocess
from robot_app.records import STATES, Decision, Detection, Event
from robot_app.viz import geometry as geo
from robot_app.viz import layout as L
from robot_app.viz.spec import RerunSpec

log = logging.getLogger(__name__)

_STOP = object()
_DROPPABLE = ("frame", "detection", "decision", "pose")
_LEVELS = {
    "fault": "ERROR",
    "collision": "ERROR",
    "fall": "ERROR",
    "bump": "ERROR",
    "disconnect": "WARN",
    "stale": "WARN",
}
RAW_RGBA = (70, 130, 200, 255)
AMBIENT_RGBA = (255, 150, 40, 110)
FRAME_RGBA = (70, 130, 200, 255)
MEAN_RGBA = (255, 150, 40, 255)
DEFAULT_RANGE_M = 1.0
DEFAULT_ROBOT_RADIUS_M = 0.17


def sensor_dicts(info: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``info["sensors"]`` (or the world's mounts) as dicts with every key filled."""
    world = info.get("world")
    items = info.get("sensors")
    if not items and world is not None:
        items = [
            {
                "name": m.name,
                "position": m.position,
                "yaw_deg": m.yaw_deg,
                "pitch_deg": m.pitch_deg,
                "roll_deg": m.roll_deg,
            }
            for m in world.sensors
        ]
    out = []
    for s in items or []:
        out.append(
            {
                "name": str(s["name"]),
                "position": tuple(
                    float(v) for v in s.get("position", s.get("position_m", (0.0, 0.0, 0.1)))
                ),
                "yaw_deg": float(s.get("yaw_deg", 0.0)),
                "pitch_deg": float(s.get("pitch_deg", 0.0)),
                "roll_deg": float(s.get("roll_deg", 0.0)),
                "range_m": float(s.get("range_m") or DEFAULT_RANGE_M),
            }
        )
    return out


def model_summary(model: Any, summary: Mapping[str, Any] | None) -> dict[str, Any]:
    """Component count, estimated false-positive rate, target FPR and range of a model,
    from ``summary`` first (keys ``n_components``/``components``, ``estimated_fpr``/
    ``expected_fpr``/``fpr``/``false_positive_rate``, ``target_fpr``, ``range_m`` (a
    number, or per zone: the largest is shown)), else the model."""
    s = dict(summary or {})

    def pick(*keys, default=None):
        for k in keys:
            if s.get(k) is not None:
                return s[k]
        return default

    return {
        "n_components": pick(
            "n_components", "components", default=getattr(model, "n_components_", None)
        ),
        "estimated_fpr": pick("estimated_fpr", "expected_fpr", "fpr", "false_positive_rate"),
        "target_fpr": pick("target_fpr", default=getattr(model, "target_fpr", None)),
        "range_m": _scalar_range(pick("range_m")),
        "n_frames": pick("n_frames", default=getattr(model, "n_frames_", None)),
    }


def _zone_windows(model: Any) -> list[tuple[int, int]] | None:
    """Each zone's kept bins ``[(start, stop)] * zones`` of a histogram model (one window
    for all zones, or one per zone), None for a model without a trim."""
    trim = getattr(model, "trim_", None)
    if trim is None:
        trim = getattr(model, "trim", None)
    if trim is None:
        return None
    n_zones = int(getattr(model, "n_zones_", 9))
    if np.ndim(trim[0]) > 0:
        return [(int(a), int(b)) for a, b in trim]
    return [(int(trim[0]), int(trim[1]))] * n_zones


def _model_features(model: Any, h: np.ndarray, windows) -> np.ndarray | None:
    """The frame as the model sees it (flat, zones in order): the model's own feature
    map when it has one (so the view shows exactly what was scored), else the paper's
    pre-processing with the model's settings."""
    feats = getattr(model, "_features", None)
    if callable(feats):
        return np.asarray(feats(h[None], fitting=False), float)[0]
    if len(set(windows)) != 1:
        return None
    return preprocess(
        h[None],
        sigma=float(getattr(model, "sigma", 5.0)),
        trim=windows[0],
        ambient=bool(getattr(model, "ambient", True)),
        normalize=bool(getattr(model, "normalize", True)),
        norm=getattr(model, "norm", "ambient_removed"),
        norm_range=getattr(model, "norm_range", "histogram"),
    )[0].ravel()


def _scalar_range(v: Any) -> float | None:
    """A range, or the largest of per-zone ranges."""
    if v is None:
        return None
    arr = np.asarray(v, float).ravel()
    return float(arr.max()) if arr.size else None


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


class RerunSink:
    """A ``SessionSink`` that logs to rerun (see the module docstring).

    Parameters
    ----------
    spec : RerunSpec or None
        Where the recording goes (``parse_rerun_spec``). None: ``recording`` is used as
        its caller set it up (tests: ``rr.RecordingStream`` + ``save``/``memory_recording``).
    app_id : str
        The rerun application id.
    recording : rr.RecordingStream or None
        Log to this stream instead of a new one (one per test keeps tests apart).
    histogram_sensor : str or None
        The sensor whose nine zone histograms are drawn; None: ``"centre"`` if there is
        one, else the first.
    max_pending : int
        Droppable items allowed to wait for the worker before new ones are dropped.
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
    """

    def __init__(
        self,
        spec: RerunSpec | None,
        *,
        app_id: str = "robot-app",
        recording: rr.RecordingStream | None = None,
        histogram_sensor: str | None = None,
        max_pending: int = 64,
        pose_interval_s: float = 0.1,
        histogram_interval_s: float = 0.5,
        when_full: str = "drop",
    ) -> None:
        if when_full not in ("drop", "wait"):
            raise ConfigError(f"RerunSink: when_full must be 'drop' or 'wait', got {when_full!r}")
        self.histogram_interval_s = float(histogram_interval_s)
        self.spec = spec
        self.pose_interval_s = float(pose_interval_s)
        self.histogram_sensor = histogram_sensor
        self.max_pending = int(max_pending)
        self.rec = recording if recording is not None else rr.RecordingStream(app_id)
        self._owns_sink = spec is not None
        if spec is not None:
            self._open(spec)
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self.when_full = when_full
        self._slots = threading.Semaphore(self.max_pending)
        self.dropped = dict.fromkeys(_DROPPABLE, 0)
        self.errors = 0
        self._error_kinds: set[str] = set()
        self._closed = False
        # worker state
        self._sensors: dict[str, dict[str, Any]] = {}
        self._footprints: dict[str, list[np.ndarray]] = {}
        self._zone_shape_dirty: set[str] = set()
        self._zone_colours: dict[str, np.ndarray] = {}
        self._thresholds: dict[str, float] = {}
        self._models: dict[str, dict[str, Any]] = {}
        self._pose: tuple[float, float, float] | None = None
        self._had_pose_call = False
        self._pose_t_s = -math.inf
        self._pose_later: tuple[float, Any] | None = None
        self._trail = geo.Trail()
        self._bar_styles: dict[str, tuple] = {}
        self._hist_t_s = -math.inf
        self._hist_frame: Any = None
        self._state: str | None = None
        self._seq = 0
        self._t_s = 0.0
        self._robot_radius_m = DEFAULT_ROBOT_RADIUS_M
        self._thread = threading.Thread(target=self._run, name="rerun-sink", daemon=True)
        self._thread.start()

    def _open(self, spec: RerunSpec) -> None:
        try:
            if spec.mode == "save":
                self.rec.save(str(spec.path))
            elif spec.mode == "connect":
                self.rec.connect_grpc(spec.url) if spec.url else self.rec.connect_grpc()
            else:
                self.rec.spawn(connect=True)
        except Exception as err:  # rerun raises its own types (and RuntimeError)
            raise ConfigError(f"--rerun {spec}: {err}") from err

    # -- the SessionSink interface: enqueue only ------------------------------------
    def _put(self, kind: str, *args: Any) -> None:
        if self._closed:
            return
        if kind in _DROPPABLE:
            if not self._slots.acquire(blocking=self.when_full == "wait"):
                self.dropped[kind] += 1
                return
        self._queue.put((kind, args))

    def start(self, info: dict[str, Any]) -> None:
        self._put("start", info)

    def frame(self, seq: int, frame: Any) -> None:
        self._put("frame", seq, frame)

    def detection(self, det: Detection, frame: Any, model: Any) -> None:
        self._put("detection", det, frame, model)

    def decision(self, dec: Decision) -> None:
        self._put("decision", dec)

    def event(self, ev: Event) -> None:
        self._put("event", ev)

    def pose(self, t_s: float, pose: tuple[float, float, float]) -> None:
        self._put("pose", t_s, pose)

    def model(self, sensor: str, model: Any, summary: dict[str, Any]) -> None:
        self._put("model", sensor, model, summary)

    def close(self, timeout_s: float = 10.0) -> None:
        """Draw what is queued (up to ``timeout_s``), then close the recording."""
        if self._closed:
            return
        self._queue.put(("close", ()))
        self._queue.put((_STOP, ()))
        self._closed = True
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            log.warning("rerun view: %.0f s were not enough to draw what was queued", timeout_s)
        n = sum(self.dropped.values())
        if n:
            log.warning("rerun view: dropped %d items to keep up (%s)", n, self.dropped)
        try:
            self.rec.flush(timeout_sec=timeout_s)
        except Exception as err:  # an unreachable viewer: what was not sent is lost
            log.warning("rerun view: could not deliver everything: %s", err)
        if self._owns_sink:
            self.rec.disconnect()

    def __enter__(self) -> RerunSink:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the worker -----------------------------------------------------------------
    def _run(self) -> None:
        while True:
            kind, args = self._queue.get()
            if kind is _STOP:
                return
            try:
                getattr(self, f"_on_{kind}")(*args)
            except Exception:  # a view must never take the robot down
                self.errors += 1
                if kind not in self._error_kinds:
                    self._error_kinds.add(kind)
                    log.exception("rerun view: drawing a %s failed (further ones not shown)", kind)
            finally:
                if kind in _DROPPABLE:
                    self._slots.release()

    def _log(self, path: str, *archetypes: Any, static: bool = False) -> None:
        self.rec.log(path, *archetypes, static=static)
        # Let the control loop have the interpreter now: without this it may wait for
        # the switch interval (5 ms) while this thread converts the next batch.
        time.sleep(0)

    def _bars(self, path: str, values, *, abscissa=None, widths=None, color=None) -> None:
        """A bar chart whose style (abscissa, widths, colour) is logged with the first
        values and again only when it changes; otherwise the values alone are logged (the
        viewer keeps the latest style; converting a tensor costs ~0.1 ms in rerun's
        Python layer, so this saves most of the cost)."""
        key = (
            None if abscissa is None else (float(abscissa[0]), len(abscissa)),
            None if widths is None else (float(widths[0]), len(widths)),
            color,
        )
        vals = np.asarray(values, np.float32)
        if self._bar_styles.get(path) != key:
            self._bar_styles[path] = key
            self._log(path, rr.BarChart(vals, abscissa=abscissa, widths=widths, color=color))
        else:
            self._log(path, rr.BarChart.from_fields(values=vals))

    def _time(self, t_s: float, seq: int | None = None) -> None:
        if seq is not None:
            self._seq = max(self._seq, int(seq))
        if math.isfinite(t_s):
            self._t_s = float(t_s)
        self.rec.set_time(L.TIMELINE_SEQ, sequence=self._seq)
        self.rec.set_time(L.TIMELINE_T, duration=self._t_s)

    def _on_start(self, info: dict[str, Any]) -> None:
        rec = self.rec
        world = info.get("world")
        sensors = sensor_dicts(info)
        self._sensors = {s["name"]: s for s in sensors}
        self._footprints = {s["name"]: geo.zone_footprints(s) for s in sensors}
        self._zone_shape_dirty = set(self._footprints)
        names = list(self._sensors)
        hist = self.histogram_sensor
        if hist is None and names:
            hist = "centre" if "centre" in self._sensors else names[0]
        if hist is not None and hist not in self._sensors:
            log.warning("rerun view: no sensor %r for the histograms; have %s", hist, names)
            hist = names[0] if names else None
        self.histogram_sensor = hist
        roll = self._sensors[hist]["roll_deg"] if hist else 0.0
        rec.send_blueprint(L.blueprint(names, hist, roll, world is not None))
        if world is not None:
            self._robot_radius_m = float(world.robot.radius_m)
            x, y, yaw_deg = world.robot.start
            self._pose = (float(x), float(y), math.radians(float(yaw_deg)))
            self._log_world(world)
        self._robot_radius_m = float(info.get("robot_radius_m") or self._robot_radius_m)
        for i, name in enumerate(names):
            self._log(
                f"{L.PROBABILITY}/{L.part(name)}",
                rr.SeriesLines(names=name, colors=_series_colour(i), widths=2.0),
                static=True,
            )
        self._log(
            f"{L.PROBABILITY}/threshold",
            rr.SeriesLines(names="threshold", colors=(220, 30, 30), widths=1.0),
            static=True,
        )
        self._log(
            f"{L.VELOCITY}/v_mps", rr.SeriesLines(names="v m/s", colors=(70, 130, 200)), static=True
        )
        self._log(
            f"{L.VELOCITY}/omega_radps",
            rr.SeriesLines(names="omega rad/s", colors=(230, 120, 30)),
            static=True,
        )
        self._time(0.0)
        mode = info.get("mode", "?")
        where = f", world {world.name}" if world is not None else ""
        self._log(
            L.LOG,
            rr.TextLog(f"session start: {mode}, sensors {', '.join(names)}{where}", level="INFO"),
        )
        self._log_robot_body()
        self._log_pose()
        for name in names:
            self._log_zones(name)

    def _log_world(self, world) -> None:
        img, (x0, y1), res = geo.floor_image(world)
        # the map is drawn with y up: view coordinates are (x, -y)
        self._log(
            f"{L.MAP}/floor",
            rr.Image(img, draw_order=-10.0),
            rr.Transform3D(translation=(x0, -y1, 0.0), scale=(res, res, 1.0)),
            static=True,
        )
        for i, r in enumerate(world.regions):
            label = r.material + (f" {r.z_m * 100:+.1f} cm" if r.z_m else "")
            self._log(
                f"{L.MAP}/regions/{i}",
                rr.LineStrips2D(
                    [_v(np.vstack([r.polygon, r.polygon[:1]]))],
                    colors=[(60, 60, 60)],
                    radii=0.004,
                    labels=[label],
                    show_labels=True,
                    draw_order=1.0,
                ),
                static=True,
            )
        edges = geo.surface_edges(world)
        if edges:
            self._log(
                f"{L.MAP}/edges",
                rr.LineStrips2D(
                    [_v(e["points"]) for e in edges],
                    colors=[(230, 20, 20) if e["kind"] == "edge" else (240, 140, 0) for e in edges],
                    radii=0.012,
                    labels=[_edge_label(e) for e in edges],
                    show_labels=False,
                    draw_order=2.0,
                ),
                static=True,
            )
        clearance = world.robot.clearance_m
        for ob in world.obstacles:
            strips, radii = geo.obstacle_strips(ob)
            h = ob.height_m()
            colour = (40, 40, 40) if h > clearance else (60, 150, 60)
            base = f"{L.MAP}/obstacles/{L.part(ob.name)}"
            self._log(
                f"{base}/outline",
                rr.LineStrips2D(
                    [_v(s) for s in strips],
                    colors=[colour],
                    radii=[max(r, 0.004) for r in radii],
                    draw_order=3.0,
                ),
                static=True,
            )
            cx, cy = geo.obstacle_centre(ob)
            self._log(
                f"{base}/label",
                rr.Points2D(
                    [_v(np.array([[cx, cy]]))[0]],
                    radii=0.006,
                    colors=[colour],
                    labels=[f"{ob.name} {h * 100:.1f} cm"],
                    show_labels=True,
                    draw_order=4.0,
                ),
                static=True,
            )

    def _on_frame(self, seq: int, frame: Any) -> None:
        self._time(float(frame.t_s), seq)
        name = frame.sensor
        s = self._sensors.get(name)
        if s is None:
            return
        if name not in self._zone_colours:  # no detection yet: the on-sensor distances
            d = np.asarray(frame.distances_mm)
            self._log(
                f"{L.SENSORS}/{L.part(name)}/labels",
                rr.Points2D(
                    _grid_positions(),
                    radii=0.01,
                    colors=[(255, 255, 255)],
                    labels=[
                        f"z{z} {int(d[z])} mm" for z in geo.zone_image_grid(s["roll_deg"]).ravel()
                    ],
                    show_labels=True,
                ),
            )
        if name == self.histogram_sensor and self._histograms_due(float(frame.t_s)):
            self._hist_frame = frame
            h = np.asarray(frame.histograms)
            amb = ambient_level(h)
            n_bins = h.shape[1]
            for z in range(h.shape[0]):
                base = f"{L.HIST_RAW}/z{z}"
                self._bars(f"{base}/counts", h[z], color=RAW_RGBA)
                # one bar as wide as the histogram: abscissa is a bar's left edge
                self._bars(
                    f"{base}/ambient", [amb[z]], abscissa=[0.0], widths=[n_bins], color=AMBIENT_RGBA
                )

    def _histograms_due(self, t_s: float) -> bool:
        if t_s - self._hist_t_s < self.histogram_interval_s and t_s >= self._hist_t_s:
            return False
        self._hist_t_s = t_s
        return True

    def _on_detection(self, det: Detection, frame: Any, model: Any) -> None:
        self._time(float(det.t_s), det.seq)
        name = det.sensor
        thr = self._threshold(name, model)
        self._log(f"{L.PROBABILITY}/{L.part(name)}", rr.Scalars(float(det.probability)))
        self._log(f"{L.PROBABILITY}/threshold", rr.Scalars(thr))
        s = self._sensors.get(name)
        zp = np.asarray(det.zone_probability, float)
        self._zone_colours[name] = geo.probability_rgba(zp, thr)
        if s is None:
            return
        if det.range_m and abs(det.range_m - s["range_m"]) > 1e-9 and det.range_m > 0:
            s["range_m"] = float(det.range_m)
            self._footprints[name] = geo.zone_footprints(s)
            self._zone_shape_dirty.add(name)
        rgba = geo.probability_rgba(zp, thr, alpha=255)  # (9, 4)
        img = np.moveaxis(as_image(rgba.T, geo.image_roll(s["roll_deg"])), 0, -1)  # (3, 3, 4)
        base = f"{L.SENSORS}/{L.part(name)}"
        self._log(f"{base}/deviation", rr.Image(img))
        self._log(
            f"{base}/labels",
            rr.Points2D(
                _grid_positions(),
                radii=0.01,
                colors=[(0, 0, 0)],
                labels=[f"z{z} {zp[z]:.2f}" for z in geo.zone_image_grid(s["roll_deg"]).ravel()],
                show_labels=True,
            ),
        )
        self._log_zones(name)
        if name == self.histogram_sensor and frame is not None and frame is self._hist_frame:
            self._log_model_histograms(frame, model)  # the frame whose raw counts are shown

    def _log_model_histograms(self, frame: Any, model: Any) -> None:
        mixture = getattr(model, "mixture_", None)
        windows = _zone_windows(model)
        if mixture is None or windows is None:
            return  # a baseline detector: no histogram features to show
        means = np.asarray(getattr(mixture, "means", getattr(mixture, "means_", None)), float)
        feats = _model_features(model, np.asarray(frame.histograms), windows)
        widths = [b - a for a, b in windows]
        if feats is None or means.ndim != 2 or means.shape[1] != feats.size:
            return
        nearest = int(np.argmin(((means - feats[None, :]) ** 2).sum(axis=1)))
        edges = np.cumsum([0, *widths])
        for z, (a, b) in enumerate(windows):
            bins = np.arange(a, b, dtype=float)
            part = slice(edges[z], edges[z + 1])
            base = f"{L.HIST_MODEL}/z{z}"
            w = [0.45] * len(bins)
            self._bars(f"{base}/frame", feats[part], abscissa=bins, widths=w, color=FRAME_RGBA)
            self._bars(
                f"{base}/mean", means[nearest, part], abscissa=bins + 0.5, widths=w, color=MEAN_RGBA
            )
        self._log(f"{L.HIST_MODEL}/component", rr.Scalars(float(nearest)))

    def _threshold(self, name: str, model: Any) -> float:
        fpr = getattr(model, "target_fpr", None)
        if fpr is not None:
            self._thresholds[name] = 1.0 - float(fpr)
        return self._thresholds.get(name, 0.95)

    def _on_decision(self, dec: Decision) -> None:
        self._time(float(dec.t_s), dec.seq)
        cmd = dec.command
        self._log(f"{L.VELOCITY}/v_mps", rr.Scalars(float(cmd.v_mps)))
        self._log(f"{L.VELOCITY}/omega_radps", rr.Scalars(float(cmd.omega_radps)))
        if cmd.state != self._state:
            self._state = cmd.state
            self._log(L.STATE, rr.StateChange(state=cmd.state))
        if dec.pose is not None and not self._had_pose_call:
            self._set_pose(dec.pose)

    def _on_event(self, ev: Event) -> None:
        self._time(float(ev.t_s))
        text = f"[{ev.kind}] {ev.message}"
        self._log(L.LOG, rr.TextLog(text, level=_LEVELS.get(ev.kind, "INFO")))
        if ev.kind == "state":
            state = ev.data.get("state") or ev.data.get("to")
            if isinstance(state, str) and state in STATES and state != self._state:
                self._state = state
                self._log(L.STATE, rr.StateChange(state=state))

    def _on_pose(self, t_s: float, pose: tuple[float, float, float]) -> None:
        self._had_pose_call = True
        if t_s - self._pose_t_s < self.pose_interval_s:
            self._pose_later = (float(t_s), pose)  # drawn with the next one due
            return
        self._draw_pose(t_s, pose)

    def _draw_pose(self, t_s: float, pose) -> None:
        self._pose_later = None
        self._pose_t_s = float(t_s)
        self._time(float(t_s))
        self._set_pose(pose)

    def _set_pose(self, pose) -> None:
        self._pose = tuple(float(v) for v in pose)
        k = self._trail.add(self._pose[0], self._pose[1])
        if k is not None and len(self._trail.strips[k]) >= 2:
            self._log(
                f"{L.MAP}/trail/{k}",
                rr.LineStrips2D(
                    [_v(np.array(self._trail.strips[k]))], colors=[(20, 20, 200)], radii=0.006
                ),
            )
        self._log_pose()

    def _log_pose(self) -> None:
        """One transform moves the robot and its zones (drawn in the robot frame)."""
        x, y, yaw = self._pose or (0.0, 0.0, 0.0)
        self._log(
            f"{L.MAP}/robot",
            rr.Transform3D(
                translation=(x, -y, 0.0),  # view coordinates are (x, -y): the turn flips too
                rotation=rr.RotationAxisAngle(axis=(0.0, 0.0, 1.0), radians=-yaw),
            ),
        )

    def _log_robot_body(self) -> None:
        r = self._robot_radius_m
        self._log(
            f"{L.MAP}/robot/body",
            rr.LineStrips2D(
                [_v(geo.circle(0.0, 0.0, r))], colors=[(20, 20, 20)], radii=0.006, draw_order=6.0
            ),
            static=True,
        )
        self._log(
            f"{L.MAP}/robot/heading",
            rr.Arrows2D(
                origins=[(0.0, 0.0)], vectors=[(r, 0.0)], colors=[(20, 20, 20)], radii=0.008,
                draw_order=6.0,
            ),
            static=True,
        )  # fmt: skip

    def _log_zones(self, name: str) -> None:
        """The zones' outlines in the robot frame (again only when their shape changed,
        e.g. a new range), then their colours."""
        footprints = self._footprints.get(name)
        if not footprints:
            return
        path = f"{L.MAP}/robot/zones/{L.part(name)}"
        colours = self._zone_colours.get(name)
        if colours is None:
            colours = np.tile(np.array(geo.GREY, np.uint8), (len(footprints), 1))
        if name in self._zone_shape_dirty:
            self._zone_shape_dirty.discard(name)
            strips = [_v(p) for p in footprints]
            self._log(path, rr.LineStrips2D(strips, colors=colours, radii=0.005, draw_order=5.0))
        else:
            self._log(path, rr.LineStrips2D.from_fields(colors=colours))

    def _on_model(self, sensor: str, model: Any, summary: dict[str, Any]) -> None:
        self._time(self._t_s)
        info = model_summary(model, summary)
        self._models[sensor] = info
        if info["target_fpr"] is not None:
            self._thresholds[sensor] = 1.0 - float(info["target_fpr"])
        if info["range_m"] and sensor in self._sensors:
            self._sensors[sensor]["range_m"] = float(info["range_m"])
            self._footprints[sensor] = geo.zone_footprints(self._sensors[sensor])
            self._zone_shape_dirty.add(sensor)
        self._log(
            L.LOG,
            rr.TextLog(
                f"[model] {sensor}: {info['n_components']} components, estimated "
                f"false-positive rate {_fmt(info['estimated_fpr'], '.3f')} "
                f"(target {_fmt(info['target_fpr'], '.3f')}), "
                f"range {_fmt(info['range_m'], '.2f')} m",
                level="INFO",
            ),
        )
        rows = [
            "| sensor | components | est. FPR | target FPR | range m | frames |",
            "|---|---|---|---|---|---|",
        ]
        for name, m in self._models.items():
            rows.append(
                f"| {name} | {_fmt(m['n_components'], '')} | {_fmt(m['estimated_fpr'], '.3f')} "
                f"| {_fmt(m['target_fpr'], '.3f')} | {_fmt(m['range_m'], '.2f')} "
                f"| {_fmt(m['n_frames'], '')} |"
            )
        self._log(L.MODELS, rr.TextDocument("\n".join(rows), media_type="text/markdown"))

    def _on_close(self) -> None:
        if self._pose_later is not None:
            self._draw_pose(*self._pose_later)
        n = sum(self.dropped.values())
        if n:
            self._time(self._t_s)
            self._log(
                L.LOG,
                rr.TextLog(f"view dropped {n} items to keep up: {self.dropped}", level="WARN"),
            )


def _grid_positions() -> list[tuple[float, float]]:
    """Pixel centres of a 3x3 image in reading order."""
    return [(c + 0.5, r + 0.5) for r in range(3) for c in range(3)]


def _v(points: np.ndarray) -> np.ndarray:
    """World (x, y) -> view coordinates (x, -y): the 2D view's y axis points down."""
    p = np.asarray(points, float)
    return np.stack([p[:, 0], -p[:, 1]], axis=1)


def _edge_label(e: dict) -> str:
    d = e["drop_m"]
    what = "edge" if e["kind"] == "edge" else "step"
    return f"{what}, no floor" if not math.isfinite(d) else f"{what} {d:.2f} m"


_PALETTE = [
    (31, 119, 180),
    (44, 160, 44),
    (148, 103, 189),
    (140, 86, 75),
    (23, 190, 207),
    (188, 189, 34),
]


def _series_colour(i: int) -> tuple[int, int, int]:
    return _PALETTE[i % len(_PALETTE)]
