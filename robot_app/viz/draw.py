"""``Drawer``: turns view messages (``robot_app.viz.wire``) into rerun calls. It runs in
the view process (``robot_app.viz.child``), never in the robot's: this module and
``layout`` are the only ones that import rerun.

Timelines: ``t_s`` (duration: the frame's sensor time, the session clock) and ``seq``
(the frame sequence number; events and poses carry the latest one).
"""

from __future__ import annotations

import logging
import math
import os
import sys
from typing import Any

import numpy as np
import rerun as rr

from drivers.tmf8820.zones import as_image
from robot_app.detection import ambient_level, preprocess
from robot_app.detection.preprocess import zone_features
from robot_app.records import STATES
from robot_app.viz import geometry as geo
from robot_app.viz import layout as L
from robot_app.viz.wire import Message

log = logging.getLogger(__name__)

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
DEFAULT_ROBOT_RADIUS_M = 0.17


def open_recording(rec: rr.RecordingStream, spec: dict[str, Any] | None) -> None:
    """Point ``rec`` where ``spec`` (``{"mode", "url", "path"}``) says; None: memory."""
    if spec is None:
        rec.memory_recording()
    elif spec["mode"] == "save":
        rec.save(str(spec["path"]))
    elif spec["mode"] == "connect":
        rec.connect_grpc(spec["url"]) if spec.get("url") else rec.connect_grpc()
    elif spec["mode"] == "spawn":
        _viewer_on_path()
        rec.spawn(connect=True)
    else:
        raise ValueError(f"unknown recording mode {spec['mode']!r}")


def _viewer_on_path() -> None:
    """rerun looks for its viewer on PATH; pip puts it beside this interpreter, which is
    not on PATH when the venv is used without being activated (``.venv/bin/robot-app``)."""
    here = os.path.dirname(sys.executable)
    if os.path.isfile(os.path.join(here, "rerun")):
        parts = os.environ.get("PATH", "").split(os.pathsep)
        if here not in parts:
            os.environ["PATH"] = os.pathsep.join([here, *[p for p in parts if p]])


def _fmt(v: Any, spec: str) -> str:
    return "-" if v is None else format(v, spec)


class Drawer:
    """Draws one session into ``rec`` from the messages the robot's process sends."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self._sensors: dict[str, dict[str, Any]] = {}
        self._footprints: dict[str, list[np.ndarray]] = {}
        self._zone_shape_dirty: set[str] = set()
        self._zone_colours: dict[str, np.ndarray] = {}
        self._models: dict[str, dict[str, Any]] = {}
        self._model_views: dict[str, tuple[dict[str, Any], np.ndarray]] = {}
        self._pose: tuple[float, float, float] | None = None
        self._had_pose_call = False
        self._trail = geo.Trail()
        self._bar_styles: dict[str, tuple] = {}
        self._hist: tuple[int, np.ndarray] | None = None  # (hist_id, histograms) last drawn
        self._state: str | None = None
        self._seq = 0
        self._t_s = 0.0
        self._robot_radius_m = DEFAULT_ROBOT_RADIUS_M
        self.histogram_sensor: str | None = None

    def handle(self, msg: Message) -> None:
        getattr(self, f"_on_{msg.kind}")(msg.fields, msg.arrays)

    # -- helpers ----------------------------------------------------------------------
    def _log(self, path: str, *archetypes: Any, static: bool = False) -> None:
        self.rec.log(path, *archetypes, static=static)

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

    # -- messages ---------------------------------------------------------------------
    def _on_start(self, f: dict[str, Any], _arrays) -> None:
        world = _rebuild_world(f.get("world"))
        sensors = f.get("sensors") or []
        self._sensors = {s["name"]: dict(s) for s in sensors}
        self._footprints = {n: geo.zone_footprints(s) for n, s in self._sensors.items()}
        self._zone_shape_dirty = set(self._footprints)
        names = list(self._sensors)
        hist = f.get("histogram_sensor")
        self.histogram_sensor = hist
        roll = self._sensors[hist]["roll_deg"] if hist else 0.0
        self.rec.send_blueprint(L.blueprint(names, hist, roll, world is not None))
        if world is not None:
            self._robot_radius_m = float(world.robot.radius_m)
            x, y, yaw_deg = world.robot.start
            self._pose = (float(x), float(y), math.radians(float(yaw_deg)))
            self._log_world(world)
        self._robot_radius_m = float(f.get("robot_radius_m") or self._robot_radius_m)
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
        mode = f.get("mode", "?")
        where = f", world {world.name}" if world is not None else ""
        self._log(
            L.LOG,
            rr.TextLog(f"session start: {mode}, sensors {', '.join(names)}{where}", level="INFO"),
        )
        self._log_robot_body()
        self._log_path_zones(f.get("path_check"))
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

    def _on_frame(self, f: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self._time(float(f["t_s"]), f["seq"])
        name = f["sensor"]
        s = self._sensors.get(name)
        if s is None:
            return
        if name not in self._zone_colours and "distances" in arrays:  # the on-sensor distances
            d = arrays["distances"]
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
        h = arrays.get("histograms")
        if h is not None and f.get("hist_id") is not None:
            self._hist = (int(f["hist_id"]), h)
            amb = ambient_level(h)
            n_bins = h.shape[1]
            for z in range(h.shape[0]):
                base = f"{L.HIST_RAW}/z{z}"
                self._bars(f"{base}/counts", h[z], color=RAW_RGBA)
                # one bar as wide as the histogram: abscissa is a bar's left edge
                self._bars(
                    f"{base}/ambient", [amb[z]], abscissa=[0.0], widths=[n_bins], color=AMBIENT_RGBA
                )

    def _on_detection(self, f: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self._time(float(f["t_s"]), f["seq"])
        name = f["sensor"]
        thr = float(f["thr"])
        self._log(f"{L.PROBABILITY}/{L.part(name)}", rr.Scalars(float(f["probability"])))
        self._log(f"{L.PROBABILITY}/threshold", rr.Scalars(thr))
        s = self._sensors.get(name)
        zp = np.asarray(arrays["zone_probability"], float)
        self._zone_colours[name] = geo.probability_rgba(zp, thr)
        if s is None:
            return
        rng = f.get("range_m")
        if rng and rng > 0 and abs(rng - s["range_m"]) > 1e-9:
            s["range_m"] = float(rng)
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
        hist_id = f.get("hist_id")
        if hist_id is not None and self._hist is not None and self._hist[0] == hist_id:
            self._log_model_histograms(name, self._hist[1])  # the frame whose counts are shown

    def _on_model_view(self, f: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        self._model_views[f["sensor"]] = (f, np.asarray(arrays["means"], float))

    def _log_model_histograms(self, sensor: str, h: np.ndarray) -> None:
        mv = self._model_views.get(sensor)
        if mv is None:
            return  # a baseline detector: no histogram features to show
        f, means = mv
        windows = [(int(a), int(b)) for a, b in f["windows"]]
        feats = _features(h, f, windows)
        if means.ndim != 2 or means.shape[1] != feats.size:
            return
        nearest = int(np.argmin(((means - feats[None, :]) ** 2).sum(axis=1)))
        widths = [b - a for a, b in windows]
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

    def _on_decision(self, f: dict[str, Any], _arrays) -> None:
        self._time(float(f["t_s"]), f["seq"])
        self._log(f"{L.VELOCITY}/v_mps", rr.Scalars(float(f["v_mps"])))
        self._log(f"{L.VELOCITY}/omega_radps", rr.Scalars(float(f["omega_radps"])))
        state = f["state"]
        if state != self._state:
            self._state = state
            self._log(L.STATE, rr.StateChange(state=state))
        if f.get("pose") is not None and not self._had_pose_call:
            self._set_pose(f["pose"])

    def _on_event(self, f: dict[str, Any], _arrays) -> None:
        self._time(float(f["t_s"]))
        kind = f["kind"]
        self._log(L.LOG, rr.TextLog(f"[{kind}] {f['message']}", level=_LEVELS.get(kind, "INFO")))
        state = f.get("state")
        if isinstance(state, str) and state in STATES and state != self._state:
            self._state = state
            self._log(L.STATE, rr.StateChange(state=state))

    def _on_pose(self, f: dict[str, Any], _arrays) -> None:
        self._had_pose_call = True
        self._time(float(f["t_s"]))
        self._set_pose(f["pose"])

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

    def _log_path_zones(self, check: dict[str, Any] | None) -> None:
        """The policy's stop, approach and beside zones around the robot (robot frame,
        static: they move with the robot's transform)."""
        if not check or not check.get("zones"):
            return
        names = list(check["zones"])
        self._log(
            f"{L.MAP}/robot/path_zones",
            rr.LineStrips2D(
                [_v(np.asarray(check["zones"][n], float)) for n in names],
                colors=[geo.PATH_ZONE_RGB.get(n, (120, 120, 120)) for n in names],
                radii=0.003,
                labels=names,
                show_labels=False,
                draw_order=5.5,
            ),
            static=True,
        )

    def _on_local_map(self, f: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
        """The policy's located deviations (robot frame), coloured by kind, fading with
        age; each labelled with its kind and age."""
        self._time(float(f["t_s"]))
        xy = np.asarray(arrays["xy"], float).reshape(-1, 2)
        kind = np.asarray(arrays["kind"], int)
        age = np.asarray(arrays["age_s"], float)
        labels = [
            f"{geo.MAP_LABEL[geo.MAP_KINDS[min(k, len(geo.MAP_KINDS) - 1)]]} {a:.1f} s"
            for k, a in zip(kind, age, strict=True)
        ]
        self._log(
            f"{L.MAP}/robot/local_map",
            rr.Points2D(
                _v(xy),
                colors=geo.map_points_rgba(kind, age, arrays["ttl_s"]),
                radii=0.015,
                labels=labels,
                draw_order=7.0,
            ),
        )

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

    def _on_model(self, f: dict[str, Any], _arrays) -> None:
        self._time(self._t_s)
        sensor = f["sensor"]
        info = f["info"]
        self._models[sensor] = info
        if info.get("range_m") and sensor in self._sensors:
            self._sensors[sensor]["range_m"] = float(info["range_m"])
            self._footprints[sensor] = geo.zone_footprints(self._sensors[sensor])
            self._zone_shape_dirty.add(sensor)
        self._log(
            L.LOG,
            rr.TextLog(
                f"[model] {sensor}: {info.get('n_components')} components, estimated "
                f"false-positive rate {_fmt(info.get('estimated_fpr'), '.3f')} "
                f"(target {_fmt(info.get('target_fpr'), '.3f')}), "
                f"range {_fmt(info.get('range_m'), '.2f')} m",
                level="INFO",
            ),
        )
        rows = [
            "| sensor | components | est. FPR | target FPR | range m | frames |",
            "|---|---|---|---|---|---|",
        ]
        for name, m in self._models.items():
            rows.append(
                f"| {name} | {_fmt(m.get('n_components'), '')} "
                f"| {_fmt(m.get('estimated_fpr'), '.3f')} "
                f"| {_fmt(m.get('target_fpr'), '.3f')} | {_fmt(m.get('range_m'), '.2f')} "
                f"| {_fmt(m.get('n_frames'), '')} |"
            )
        self._log(L.MODELS, rr.TextDocument("\n".join(rows), media_type="text/markdown"))

    def _on_close(self, f: dict[str, Any], _arrays) -> None:
        dropped = {k: int(v) for k, v in (f.get("dropped") or {}).items() if v}
        n = sum(dropped.values())
        if n:
            self._time(self._t_s)
            self._log(
                L.LOG, rr.TextLog(f"view dropped {n} items to keep up: {dropped}", level="WARN")
            )


def _features(h: np.ndarray, f: dict[str, Any], windows: list[tuple[int, int]]) -> np.ndarray:
    """The frame as the model sees it (flat, zones in order): ``SurfaceModel``'s feature
    map, with the settings the robot's process sent (``prepare.model_view``)."""
    opts = {k: f[k] for k in ("sigma", "ambient", "normalize", "norm", "norm_range")}
    if f["per_zone"]:
        return np.asarray(zone_features(h[None], tuple(windows), **opts), float)[0]
    return np.asarray(preprocess(h[None], trim=windows[0], **opts), float)[0].ravel()


def _rebuild_world(w: dict[str, Any] | None):
    """The world from its plain description (``World.to_dict()``, where, base_dir)."""
    if w is None:
        return None
    from sim.world_loader import load_world_dict

    return load_world_dict(w["doc"], w.get("where", "<view>"), base_dir=w.get("base_dir"))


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
