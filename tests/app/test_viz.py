"""The rerun view: the --rerun flag, what it draws (read back from a saved recording with
rerun's own reader), the zone geometry, and that it never holds up the caller."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import uuid
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from drivers.errors import ConfigError
from drivers.tmf8820 import zones
from drivers.tmf8820.frame import Frame
from robot_app.detection import SurfaceModel, ambient_level, preprocess
from robot_app.records import Command, Decision, Detection, Event
from robot_app.viz import geometry as geo
from robot_app.viz import parse_rerun_spec
from sim.world import load_world
from tests.conftest import synthetic_frames

ROOT = Path(__file__).resolve().parents[2]
WORLD = ROOT / "configs" / "worlds" / "default.yaml"


# -- the flag ---------------------------------------------------------------------------
# close() returns as soon as the view has drawn what was sent; the bound only matters on a
# loaded machine, where the default 10 s is a matter of timing
PATIENT_S = 300.0

def test_rerun_spec_values(tmp_path):
    assert parse_rerun_spec("spawn").mode == "spawn"
    c = parse_rerun_spec("connect")
    assert (c.mode, c.url) == ("connect", None)
    c = parse_rerun_spec("connect=rerun+http://10.0.0.5:9876/proxy")
    assert c.url == "rerun+http://10.0.0.5:9876/proxy" and str(c).startswith("connect=")
    s = parse_rerun_spec(f"save={tmp_path / 'run.rrd'}")
    assert s.mode == "save" and s.path == tmp_path / "run.rrd"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "expected spawn"),
        ("spawnx", "expected spawn"),
        ("spawn=1", "expected spawn"),
        ("save", "needs a file"),
        ("save=", "needs a file"),
        ("save=/no/such/folder/x.rrd", "does not exist"),
        ("connect=", "URL is empty"),
        ("connect=localhost:9876", "not a URL"),
        ("save=run.rrd,spawn", "one view at a time"),
        ("connect=rerun+http://10.0.0.5:9876/proxy, save=a.rrd", "one view at a time"),
    ],
)
def test_bad_rerun_specs_are_clear_config_errors(text, words):
    with pytest.raises(ConfigError, match="--rerun") as err:
        parse_rerun_spec(text)
    assert words in str(err.value)


def test_an_empty_rerun_flag_is_a_usage_error_not_ignored(tmp_path):
    r = subprocess.run(
        [sys.executable, "-m", "robot_app.cli", "sim", "--rerun", "", "--duration", "1",
         "--log-dir", str(tmp_path)],
        capture_output=True, text=True, cwd=ROOT, timeout=120,
    )  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert "--rerun is empty" in r.stderr and "Traceback" not in r.stderr
    assert not any(tmp_path.iterdir())  # refused before a session began


def test_save_into_a_folder_is_refused(tmp_path):
    with pytest.raises(ConfigError, match="is a folder"):
        parse_rerun_spec(f"save={tmp_path}")


def test_importing_the_view_package_does_not_import_rerun():
    code = (
        "import sys, robot_app.viz as v; v.parse_rerun_spec('spawn'); print('rerun' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


# -- geometry ---------------------------------------------------------------------------
@pytest.mark.parametrize("roll", [0.0, 90.0, -90.0, 180.0, 37.0])
def test_mount_rotation_is_the_emulators(roll):
    from sim.emulator import rotation_ypr

    got = geo.mount_rotation(25.0, 17.1, roll)
    want = rotation_ypr(math.radians(25.0), math.radians(17.1), math.radians(roll))
    assert np.allclose(got, want, atol=1e-12)


@pytest.mark.parametrize("roll", [0.0, 90.0, -90.0, 180.0, 30.0])
def test_zone_centres_follow_the_one_zone_table(roll):
    """Rolling a zone's roll-0 direction about the optical axis gives the direction the
    zone table gives for that roll (so footprints and centres agree with the emulator)."""
    rot = geo._rot_x(math.radians(roll))
    for z in range(9):
        az0, az1, el0, el1 = zones.zone_extent_deg(z)
        a, e = math.radians((az0 + az1) / 2), math.radians((el0 + el1) / 2)
        d0 = np.array([math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
        assert np.allclose(rot @ d0, geo.zone_centre_dir(z, roll), atol=1e-9)


@pytest.mark.parametrize("roll", [0.0, 90.0, -90.0, 180.0])
def test_footprints_left_is_left_and_top_is_far(roll):
    sensor = {"position": (0.16, 0.0, 0.1), "yaw_deg": 0.0, "pitch_deg": 17.1, "roll_deg": roll}
    centres = geo.zone_centres_floor(sensor, range_m=0.6)
    grid = zones.zone_grid(roll)
    # looking out, column 0 is the robot's left (y > 0), row 0 the top (farthest)
    assert (centres[grid[:, 0], 1] > 0.02).all() and (centres[grid[:, 2], 1] < -0.02).all()
    assert (centres[grid[0], 0] > centres[grid[2], 0] + 0.1).all()
    # each footprint contains its centre ray's floor point (up to the polygon's sampling)
    from sim.geometry import point_in_polygon

    for z, poly in enumerate(geo.zone_footprints(sensor, range_m=0.6)):
        assert point_in_polygon(centres[z : z + 1], poly[:-1])[0], z


def test_footprints_end_at_the_range_along_the_line_of_sight():
    sensor = {"position": (0.0, 0.0, 0.1), "yaw_deg": 0.0, "pitch_deg": 17.1, "roll_deg": 0.0}
    for rng in (0.3, 0.6):
        pts = np.vstack(geo.zone_footprints(sensor, range_m=rng))
        flat = np.hypot(pts[:, 0], pts[:, 1])
        assert flat.max() == pytest.approx(rng, abs=1e-9)  # the top edge, parallel to the floor
        floor_hits = np.hypot(flat, 0.1) < rng - 1e-6  # those that meet the floor in range
        assert floor_hits.any() and (np.hypot(flat, 0.1)[floor_hits] <= rng).all()


def test_world_edges_and_steps():
    edges = geo.surface_edges(load_world(WORLD))
    assert {e["kind"] for e in edges} == {"edge"} and len(edges) == 4
    assert all(e["drop_m"] == pytest.approx(0.75) for e in edges)
    length = sum(np.hypot(*np.diff(e["points"], axis=0).T).sum() for e in edges)
    assert length == pytest.approx(2 * (3.5 + 2.0), abs=0.1)
    floors = geo.surface_edges(load_world(ROOT / "configs" / "worlds" / "floors.yaml"))
    steps = [e for e in floors if e["kind"] == "step"]
    assert steps and all(e["drop_m"] == pytest.approx(0.03) for e in steps)
    # the divot [4.6, 0.3, 4.9, 0.6] is outlined all round; the joins between floors are not
    pts = np.vstack([e["points"] for e in steps])
    assert pts[:, 0].min() >= 4.6 - 1e-9 and pts[:, 0].max() <= 4.9 + 1e-9


def test_floor_image_colours_regions_and_the_floor_below():
    world = load_world(WORLD)
    img, (x0, y1), res = geo.floor_image(world)
    centre = img[int((y1 - 0.0) / res), int((0.0 - x0) / res)]
    assert tuple(centre[:3]) == geo.material_rgb("solid_carpet") and centre[3] == 255
    below = img[0, 0]  # the margin outside the table: the wood 0.75 m down, darkened
    assert tuple(below[:3]) == tuple(
        np.round(np.array(geo.material_rgb("wood")) * geo.BELOW_SHADE).astype(np.uint8)
    )


def test_trail_strips_are_bounded_and_continuous():
    t = geo.Trail(min_step_m=0.01, strip_len=10)
    changed = [t.add(0.02 * i, 0.0) for i in range(95)]
    assert all(c is not None for c in changed)
    assert all(len(s) <= 10 for s in t.strips)
    for a, b in zip(t.strips, t.strips[1:]):
        assert a[-1] == b[0]
    assert t.add(0.02 * 94 + 0.001, 0.0) is None  # moved less than min_step_m


def test_probability_colours():
    c = geo.probability_rgba(np.array([0.0, 0.5, 0.94, 0.95, 1.0]), 0.95)
    assert tuple(c[0, :3]) == (40, 170, 70)
    assert (c[3:, :3] == (225, 30, 30)).all()  # at or above the threshold: red
    assert c[2, 0] > c[1, 0] > c[0, 0]  # towards yellow as it nears the threshold


# -- a session, saved and read back ---------------------------------------------------
def _frame(name, t_s, h, rng):
    return Frame(
        sensor=name,
        t_s=t_s,
        histograms=h,
        reference=np.zeros(128, np.uint32),
        distances_mm=rng.integers(100, 900, 9).astype(np.uint16),
        confidences=np.full(9, 200, np.uint8),
    )


def _read(path):
    from rerun.chunk import RrdReader

    rows = defaultdict(list)  # entity -> [(seq or None, {column: value})]
    for ch in RrdReader(str(path)).stream():
        b = ch.to_record_batch()
        cols = {}
        for n in b.schema.names:
            kind = str(b.schema.field(n).type)
            if kind.startswith("timestamp"):
                continue  # log_time: wall clock, not ours
            col = b.column(n)
            cols[n] = (
                col.cast("int64").to_pylist() if kind.startswith("duration") else col.to_pylist()
            )
        for i in range(b.num_rows):
            seq = cols["seq"][i] if "seq" in cols else None
            rows[ch.entity_path].append((seq, {n: v[i] for n, v in cols.items()}))
    for v in rows.values():
        v.sort(key=lambda r: -1 if r[0] is None else r[0])
    return rows


def _values(rows, entity, column):
    return [r[column] for _, r in rows[entity] if r.get(column) is not None]


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """A session with the default world, three sensors, fitted models and synthetic
    detections, logged through a RerunSink into a saved recording."""

    from robot_app.viz import RerunSink

    world = load_world(WORLD)
    rng = np.random.default_rng(3)
    sensors = [
        {"name": m.name, "roll_deg": r, "yaw_deg": m.yaw_deg, "pitch_deg": m.pitch_deg,
         "position": m.position, "range_m": 0.6}
        for m, r in zip(world.sensors, (0.0, -90.0, 90.0))
    ]  # fmt: skip
    models = {}
    for s in sensors:
        models[s["name"]] = SurfaceModel(components=range(1, 4)).fit(synthetic_frames(40, rng))
    path = tmp_path_factory.mktemp("viz") / "session.rrd"
    sink = RerunSink(
        parse_rerun_spec(f"save={path}"),
        recording_id=str(uuid.uuid4()),
        when_full="wait",  # every item drawn, however slow the view process is here
        histogram_interval_s=0,
    )
    sink.start({"mode": "sim", "sensors": sensors, "world": world, "config": {}})
    for name, m in models.items():
        sink.model(name, m, {"n_components": m.n_components_, "estimated_fpr": 0.04,
                             "target_fpr": m.target_fpr, "range_m": 0.6})  # fmt: skip
    events = [Event(0.0, "state", "calibrating", {"state": "calibrating"}),
              Event(0.1, "calibration", "centre: 10/30 frames"),
              Event(0.2, "disconnect", "left: port vanished"),
              Event(0.3, "reconnect", "left: reopened"),
              Event(0.4, "fault", "bumper pressed")]  # fmt: skip
    for ev in events:
        sink.event(ev)
    detections, decisions, frames, poses = [], [], [], []
    seq = 0
    latest = {}
    for k in range(12):
        pose = (0.05 * k, 0.01 * k, 0.05 * k)
        sink.pose(1.0 + 0.25 * k, pose)
        poses.append(pose)
        for s in sensors:
            seq += 1
            t = 1.0 + 0.25 * k + 0.01 * seq
            bump = 4 if k % 3 == 0 else None
            h = synthetic_frames(1, rng, bump_zone=bump, bump_counts=3e4)[0]
            fr = _frame(s["name"], t, h, rng)
            m = models[s["name"]]
            sc = m.score(h[None])
            det = Detection(s["name"], t, seq, float(sc["deviation_probability"][0]),
                            bool(sc["is_deviation"][0]), sc["zone_deviation_probability"][0],
                            float(sc["log_likelihood"][0]), sc["zone_log_likelihood"][0],
                            "abc", 0.6)  # fmt: skip
            sink.frame(seq, fr)
            sink.detection(det, fr, m)
            latest[s["name"]] = det
            cmd = Command(
                0.1 * (k % 2), 0.5 * (k % 3) - 0.5, "driving" if k % 4 else "avoiding", "x"
            )
            dec = Decision(t, seq, s["name"], cmd, dict(latest), pose=pose)
            sink.decision(dec)
            frames.append(fr)
            detections.append(det)
            decisions.append(dec)
    sink.close(timeout_s=PATIENT_S)
    assert sum(sink.dropped.values()) == 0 and sink.errors == 0
    return {
        "rows": _read(path),
        "world": world,
        "sensors": sensors,
        "models": models,
        "frames": frames,
        "detections": detections,
        "decisions": decisions,
        "events": events,
        "poses": poses,
        "sink": sink,
    }


def test_map_holds_every_obstacle_with_its_height(session):
    rows, world = session["rows"], session["world"]
    for ob in world.obstacles:
        label = _values(rows, f"/map/obstacles/{ob.name}/label", "Points2D:labels")
        assert label == [[f"{ob.name} {ob.height_m() * 100:.1f} cm"]]
        strips = _values(rows, f"/map/obstacles/{ob.name}/outline", "LineStrips2D:strips")[0]
        pts = np.vstack([np.array(s) for s in strips])
        want = np.vstack([geo.part_outline(p)[0] for p in ob.parts])
        # drawn with y flipped (the 2D view's y axis points down)
        assert np.allclose(pts.min(axis=0), [want[:, 0].min(), -want[:, 1].max()], atol=1e-5)
    obstacle_entities = {e.split("/")[3] for e in rows if e.startswith("/map/obstacles/")}
    assert obstacle_entities == {ob.name for ob in world.obstacles}
    assert len(_values(rows, "/map/edges", "LineStrips2D:strips")[0]) == 4
    assert len([e for e in rows if e.startswith("/map/regions/")]) == len(world.regions)
    assert _values(rows, "/map/floor", "Image:buffer")  # the floor picture is there


def test_probabilities_logged_equal_the_detections(session):
    rows = session["rows"]
    for s in session["sensors"]:
        want = [d.probability for d in session["detections"] if d.sensor == s["name"]]
        got = [v[0] for v in _values(rows, f"/series/probability/{s['name']}", "Scalars:scalars")]
        assert got == pytest.approx(want, abs=1e-12)
        seqs = [q for q, r in rows[f"/series/probability/{s['name']}"] if q is not None]
        assert seqs == [d.seq for d in session["detections"] if d.sensor == s["name"]]
    thr = {v[0] for v in _values(rows, "/series/probability/threshold", "Scalars:scalars")}
    assert len(thr) == 1 and thr.pop() == pytest.approx(0.95)


def test_timelines_are_sensor_time_and_sequence(session):
    rows = session["rows"]
    name = session["sensors"][0]["name"]
    dets = [d for d in session["detections"] if d.sensor == name]
    got = [r["t_s"] / 1e9 for q, r in rows[f"/series/probability/{name}"] if q is not None]
    assert got == pytest.approx([d.t_s for d in dets], abs=1e-6)


def test_zone_images_are_laid_out_as_the_zones_look(session):
    rows = session["rows"]
    for s in session["sensors"]:
        dets = [d for d in session["detections"] if d.sensor == s["name"]]
        bufs = _values(rows, f"/sensors/{s['name']}/deviation", "Image:buffer")
        assert len(bufs) == len(dets)
        for d, buf in zip(dets, bufs):
            img = np.array(buf, np.uint8).reshape(3, 3, 4)
            colours = geo.probability_rgba(d.zone_probability, 0.95, alpha=255)
            grid = zones.zone_grid(s["roll_deg"])
            for r in range(3):
                for c in range(3):
                    assert (img[r, c] == colours[grid[r, c]]).all()
        labels = _values(rows, f"/sensors/{s['name']}/labels", "Points2D:labels")[-1]
        top_left = zones.zone_grid(s["roll_deg"])[0, 0]
        assert labels[0] == f"z{top_left} {dets[-1].zone_probability[top_left]:.2f}"


def test_histograms_raw_with_ambient_and_model_view(session):
    rows, sink = session["rows"], session["sink"]
    assert sink.histogram_sensor == "centre"
    frames = [f for f in session["frames"] if f.sensor == "centre"]
    model = session["models"]["centre"]
    for z in range(9):
        counts = _values(rows, f"/hist/raw/z{z}/counts", "BarChart:values")
        assert len(counts) == len(frames)
        assert np.array_equal(counts[-1][0]["buffer"], frames[-1].histograms[z])
        amb = _values(rows, f"/hist/raw/z{z}/ambient", "BarChart:values")[-1][0]["buffer"]
        assert amb[0] == pytest.approx(ambient_level(frames[-1].histograms)[z])
    feats = preprocess(frames[-1].histograms[None], trim=model.trim)[0]
    means = model.mixture_.means
    nearest = int(np.argmin(((means - feats.reshape(1, -1)) ** 2).sum(axis=1)))
    for z in (0, 4, 8):
        got = _values(rows, f"/hist/model/z{z}/frame", "BarChart:values")[-1][0]["buffer"]
        assert np.allclose(got, feats[z])
        mean = _values(rows, f"/hist/model/z{z}/mean", "BarChart:values")[-1][0]["buffer"]
        assert np.allclose(mean, means[nearest].reshape(9, -1)[z])
    comp = _values(rows, "/hist/model/component", "Scalars:scalars")[-1][0]
    assert comp == nearest


def test_commands_state_events_and_models(session):
    rows = session["rows"]
    decs = session["decisions"]
    v = [x[0] for x in _values(rows, "/series/velocity/v_mps", "Scalars:scalars")]
    w = [x[0] for x in _values(rows, "/series/velocity/omega_radps", "Scalars:scalars")]
    assert v == pytest.approx([d.command.v_mps for d in decs])
    assert w == pytest.approx([d.command.omega_radps for d in decs])
    states = [x[0] for x in _values(rows, "/state", "StateChange:state")]
    changes = ["calibrating"]
    for d in decs:
        if d.command.state != changes[-1]:
            changes.append(d.command.state)
    assert states == changes
    texts = [t[0] for t in _values(rows, "/log", "TextLog:text")]
    levels = dict(zip(texts, [x[0] for x in _values(rows, "/log", "TextLog:level")]))
    for ev in session["events"]:
        line = f"[{ev.kind}] {ev.message}"
        assert line in texts
    assert levels["[fault] bumper pressed"] == "ERROR"
    assert levels["[disconnect] left: port vanished"] == "WARN"
    model_lines = [t for t in texts if t.startswith("[model]")]
    assert len(model_lines) == 3
    doc = _values(rows, "/models", "TextDocument:text")[-1][0]
    for name, m in session["models"].items():
        assert f"| {name} | {m.n_components_} | 0.040 | 0.050 | 0.60 |" in doc


def _view_to_world(points, transform_rows):
    """Undo the map's robot transform (translation, rotation about z) and the y flip."""
    (t,) = transform_rows["Transform3D:translation"]
    (aa,) = transform_rows["Transform3D:rotation_axis_angle"]
    ang = aa["angle"]
    c, s = math.cos(ang), math.sin(ang)
    p = np.asarray(points, float)
    view = np.stack([t[0] + c * p[:, 0] - s * p[:, 1], t[1] + s * p[:, 0] + c * p[:, 1]], axis=1)
    return np.stack([view[:, 0], -view[:, 1]], axis=1)


def test_robot_footprint_trail_and_zones_follow_the_pose(session):
    rows = session["rows"]
    last = session["poses"][-1]
    tf = [r for q, r in rows["/map/robot"] if q is not None][-1]
    body = np.array(_values(rows, "/map/robot/body", "LineStrips2D:strips")[0][0])
    assert np.allclose(_view_to_world(body, tf).mean(axis=0), last[:2], atol=0.01)
    head = _values(rows, "/map/robot/heading", "Arrows2D:vectors")[0][0]
    tip = _view_to_world(np.array([head]), tf)[0] - _view_to_world(np.zeros((1, 2)), tf)[0]
    assert math.atan2(tip[1], tip[0]) == pytest.approx(last[2], abs=1e-6)
    trail = np.vstack(
        [np.array(_values(rows, e, "LineStrips2D:strips")[-1][0]) for e in rows if "/trail/" in e]
    )
    assert np.allclose(trail[-1], [last[0], -last[1]], atol=1e-6)
    for s in session["sensors"]:
        path = f"/map/robot/zones/{s['name']}"
        strips = _values(rows, path, "LineStrips2D:strips")[-1]
        want = [geo.to_world(p, last) for p in geo.zone_footprints(s)]
        assert len(strips) == 9
        for got, w in zip(strips, want):
            assert np.allclose(_view_to_world(np.array(got), tf), w, atol=1e-5)
        colours = _values(rows, path, "LineStrips2D:colors")
        assert len(colours) == 1 + sum(d.sensor == s["name"] for d in session["detections"])
        det = [d for d in session["detections"] if d.sensor == s["name"]][-1]
        rgba = geo.probability_rgba(det.zone_probability, 0.95)
        packed = [int.from_bytes(bytes(c), "big") for c in rgba]
        assert colours[-1] == packed


def test_histograms_are_drawn_at_most_once_per_interval(tmp_path):

    from robot_app.viz import RerunSink

    path = tmp_path / "h.rrd"
    sink = RerunSink(parse_rerun_spec(f"save={path}"), histogram_interval_s=0.5, when_full="wait")
    sink.start({"mode": "robot", "sensors": [{"name": "a"}, {"name": "centre"}], "world": None})
    rng = np.random.default_rng(1)
    m = SurfaceModel(components=range(1, 3)).fit(synthetic_frames(30, rng))
    for i in range(20):  # 0.25 s apart: every other frame is drawn
        for name in ("a", "centre"):
            fr = _frame(name, 0.25 * i, synthetic_frames(1, rng)[0], rng)
            sc = m.score(fr.histograms[None])
            det = Detection(name, fr.t_s, 2 * i, 0.5, False, sc["zone_deviation_probability"][0],
                            0.0, sc["zone_log_likelihood"][0], "h", 0.8)  # fmt: skip
            sink.frame(2 * i + (name == "a"), fr)
            sink.detection(det, fr, m)
    sink.close(timeout_s=PATIENT_S)
    assert sum(sink.dropped.values()) == 0
    rows = _read(path)
    assert len(_values(rows, "/hist/raw/z0/counts", "BarChart:values")) == 10
    assert len(_values(rows, "/hist/model/z0/frame", "BarChart:values")) == 10
    assert len(_values(rows, "/series/probability/a", "Scalars:scalars")) == 20


def test_the_blueprint_is_in_the_file(tmp_path):
    from rerun.chunk import RrdReader

    from robot_app.viz import RerunSink

    path = tmp_path / "bp.rrd"
    sink = RerunSink(parse_rerun_spec(f"save={path}"))
    sink.start({"mode": "robot", "sensors": [{"name": "front", "roll_deg": -90}], "world": None})
    sink.close(timeout_s=PATIENT_S)
    reader = RrdReader(str(path))
    assert len(reader.blueprints()) == 1 and len(reader.recordings()) == 1
    entities = {ch.entity_path for ch in reader.stream()}
    assert "/map/robot/zones/front" in entities and "/map/robot/body" in entities
    assert not any(e.startswith("/map/obstacles") for e in entities)  # no world, no map


# -- never in the way ------------------------------------------------------------------
# (the view process stopped with SIGSTOP stands for a view that cannot keep up)
def _feed(sink, fr, n, events_every=None):
    done = threading.Event()

    def run():
        for i in range(n):
            sink.frame(i, fr)
            if events_every and i % events_every == 0:
                sink.event(Event(0.0, "info", f"e{i}"))
        done.set()

    threading.Thread(target=run, daemon=True).start()
    return done


def test_a_stalled_view_drops_and_counts_but_keeps_events(tmp_path):
    from robot_app.viz import RerunSink

    path = tmp_path / "stall.rrd"
    # batch, not the robot's idle priority: under full load an idle view gets no CPU at all
    sink = RerunSink(parse_rerun_spec(f"save={path}"), max_pending=4, priority="batch")
    sink.start({"mode": "robot", "sensors": [{"name": "x"}], "world": None})
    rng = np.random.default_rng(0)
    fr = _frame("x", 0.0, synthetic_frames(1, rng)[0], rng)
    n = 3000  # ~0.5 MB of messages: far more than the pipe holds
    os.kill(sink.pid, signal.SIGSTOP)
    try:
        done = _feed(sink, fr, n, events_every=500)
        assert done.wait(PATIENT_S)  # the caller never waited for the stopped view ...
        assert sink.dropped["frame"] > n // 2  # ... it dropped and counted
    finally:
        os.kill(sink.pid, signal.SIGCONT)
    sink.close(timeout_s=PATIENT_S)
    assert sink.errors == 0
    rows = _read(path)
    drawn = len(_values(rows, "/sensors/x/labels", "Points2D:labels"))
    assert drawn + sink.dropped["frame"] == n and drawn >= 4
    texts = [t[0] for t in _values(rows, "/log", "TextLog:text")]
    assert all(f"[info] e{i}" in texts for i in range(0, n, 500))  # events are never dropped
    assert any(t.startswith(f"view dropped {sink.dropped['frame']} items") for t in texts)


def test_a_headless_run_can_wait_for_the_view_instead(tmp_path):
    from robot_app.viz import RerunSink

    path = tmp_path / "wait.rrd"
    sink = RerunSink(parse_rerun_spec(f"save={path}"), max_pending=2, when_full="wait")
    sink.start({"mode": "sim", "sensors": [{"name": "x"}], "world": None})
    rng = np.random.default_rng(0)
    fr = _frame("x", 0.0, synthetic_frames(1, rng)[0], rng)
    n = 2000
    os.kill(sink.pid, signal.SIGSTOP)
    try:
        done = _feed(sink, fr, n)
        assert not done.wait(1.0)  # the caller waits while the view is stalled ...
    finally:
        os.kill(sink.pid, signal.SIGCONT)
    assert done.wait(PATIENT_S)  # ... and goes on when it catches up
    sink.close(timeout_s=PATIENT_S)
    assert sum(sink.dropped.values()) == 0
    labels = _values(_read(path), "/sensors/x/labels", "Points2D:labels")
    assert len(labels) == n
    with pytest.raises(ConfigError, match="when_full"):
        RerunSink(None, when_full="block")


def test_a_failing_draw_does_not_stop_the_view(tmp_path, caplog):
    from robot_app.viz import RerunSink

    path = tmp_path / "bad.rrd"
    sink = RerunSink(parse_rerun_spec(f"save={path}"))
    sink.start({"mode": "robot", "sensors": [{"name": "s"}], "world": None})
    sink.frame(1, object())  # not a frame
    sink.frame(2, object())
    sink.event(Event(1.0, "info", "still drawing"))
    sink.close(timeout_s=PATIENT_S)
    assert sink.errors == 2
    assert sum("drawing a frame failed" in r.message for r in caplog.records) == 1
    texts = [t[0] for t in _values(_read(path), "/log", "TextLog:text")]
    assert "[info] still drawing" in texts


FULL_DISK = """
import json, resource, signal, sys
from pathlib import Path
from robot_app import viz
from robot_app.commands import common
from robot_app.sim_run import run_sim

if __name__ == "__main__":
    root, tmp = Path(sys.argv[1]), Path(sys.argv[2])
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, hard))  # the view process's files
    sink = viz.RerunSink(viz.parse_rerun_spec(f"save={tmp / 'v.rrd'}"), when_full="wait")
    resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))  # the session log: no limit
    s = run_sim(common.load_sim_config(root / "configs/sim.yaml"), world_path=sys.argv[3],
                seed=0, duration_s=40, log_dir=str(tmp), rays_per_zone=16, sinks=[sink])
    print(json.dumps({"run": s["exit_code"], "incomplete": sink.incomplete,
                      "exit": common.exit_code(s["exit_code"], [sink])}))
"""


@pytest.mark.slow
def test_a_recording_cut_short_by_a_full_disk_makes_the_run_exit_4(tmp_path):
    """The view process may write only 300 kB (a full disk, as far as it can tell); the
    run itself ends well, but the command must not exit 0 with a broken recording."""
    script = tmp_path / "full_disk.py"
    script.write_text(FULL_DISK)
    # an open floor: the run itself must end well (the default world's bottle cap may be
    # touched, which would be exit 3 and not what this is about)
    world = ROOT / "configs/worlds/bench/open_tile.yaml"
    r = subprocess.run([sys.executable, str(script), str(ROOT), str(tmp_path), str(world)],
                       capture_output=True, text=True, cwd=ROOT, timeout=240)  # fmt: skip
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["run"] == 0 and out["exit"] == 4
    assert "could not write everything" in out["incomplete"]
    assert "recording may be incomplete" in r.stderr
    assert (tmp_path / "v.rrd").stat().st_size <= 300_000
