"""The view's local map and path-check zones (issue 19, item 5): the zones drawn are the
policy's own lanes, and a short simulated run's recording (saved, read back with
rerun's reader; no viewer) holds the policy's located deviations with their kind and
age, read at the frame they are drawn for."""

from __future__ import annotations

import uuid
from pathlib import Path

import numpy as np
import pytest

from robot_app.config import PolicyConfig
from robot_app.local_map import MapPoint
from robot_app.policy import Policy
from robot_app.viz import geometry as geo
from robot_app.viz import parse_rerun_spec
from robot_app.viz.prepare import path_check
from tests.app.test_viz import _read, _values

ROOT = Path(__file__).resolve().parents[2]


def _in_polygon(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    from sim.geometry import point_in_polygon

    return np.asarray(point_in_polygon(pts, poly[:-1]), bool)


def _boundary_distance(pts: np.ndarray, poly: np.ndarray) -> np.ndarray:
    a, b = poly[:-1], poly[1:]
    ab = b - a
    t = np.clip(((pts[:, None, :] - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0, 1)
    near = a + t[..., None] * ab
    return np.hypot(*(pts[:, None, :] - near).transpose(2, 0, 1)).min(axis=1)


CONFIGS = [
    PolicyConfig(),
    PolicyConfig(robot_radius_m=0.12, stop_margin_m=0.0, slow_margin_m=0.2, stop_gap_m=0.15),
    PolicyConfig(robot_radius_m=0.25, stop_margin_m=0.08, missing_margin_m=0.12, approach_s=3.0),
]


@pytest.mark.parametrize("cfg", CONFIGS)
@pytest.mark.parametrize("kind", ["object", "missing"])
def test_the_zones_drawn_are_the_policys_path_check(cfg, kind):
    """A point alone in the policy's map, at random places around the robot: it stops
    the robot iff it is in the stop zone drawn (for its kind), slows it in the approach
    zone, and is beside the path iff it is in a beside zone. Points within 2 mm of an
    outline (its sampled front edge) are left out."""
    import dataclasses

    policy = Policy([], cfg, cruise_mps=0.15)
    info = {"config": {"policy": dataclasses.asdict(cfg)}, "cruise_mps": policy.cruise_mps}
    zones = {k: np.asarray(v) for k, v in path_check(info)["zones"].items()}
    stop = zones["stop" if kind == "object" else "stop (missing returns)"]
    rng = np.random.default_rng(7)
    pts = rng.uniform([-0.4, -0.5], [1.0, 0.5], size=(3000, 2))
    near = np.min([_boundary_distance(pts, z) for z in zones.values()], axis=0) < 0.002
    reach = cfg.approach_s * policy.cruise_mps
    pts = pts[~near]
    in_stop = _in_polygon(pts, stop)
    in_approach = _in_polygon(pts, zones["approach"])
    in_beside = _in_polygon(pts, zones["beside left"]) | _in_polygon(pts, zones["beside right"])
    checked = {"stop": 0, "approach": 0, "beside": 0}
    for i, p in enumerate(pts):
        policy.map.points = [MapPoint(float(p[0]), float(p[1]), kind, t_s=0.0)]
        gaps, beside = policy.lanes(0.0)
        stops = bool(gaps.size) and float(gaps.min()) < cfg.stop_gap_m
        assert stops == in_stop[i], p
        if kind == "object":
            slows = bool(gaps.size) and float(gaps.min()) < cfg.stop_gap_m + reach
            assert slows == in_approach[i], p
        assert (beside > 0) == in_beside[i], p
        checked["stop"] += stops
        checked["approach"] += bool(gaps.size) and not stops
        checked["beside"] += beside > 0
    assert min(checked.values()) > 20, checked  # every zone was exercised


def test_map_colours_follow_kind_and_fade_with_age():
    kinds = np.array([0, 1, 2, 0])
    rgba = geo.map_points_rgba(
        kinds, np.array([0.0, 0.0, 0.0, 3.0]), np.array([3.0, 8.0, 3.0, 3.0])
    )
    assert [tuple(c[:3]) for c in rgba[:3]] == [geo.MAP_RGB[k] for k in geo.MAP_KINDS]
    assert rgba[0, 3] == 255 and rgba[3, 3] == 64


class Spy:
    """Reads the policy's map at every frame, as the view's sink is offered it."""

    def __init__(self) -> None:
        self.maps: dict[int, tuple] = {}

    def local_map(self, t_s, read):
        self.maps[round(t_s * 1e9)] = read()

    def __getattr__(self, name):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *a, **k: None


def _sim_recording(tmp_path, seed, duration_s):
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim
    from robot_app.viz import RerunSink

    path = tmp_path / "map.rrd"
    view = RerunSink(parse_rerun_spec(f"save={path}"), recording_id=str(uuid.uuid4()),
                     when_full="wait")  # fmt: skip
    spy = Spy()
    s = run_sim(load_sim_config(ROOT / "configs/sim.yaml"), world_path=ROOT /
                "configs/worlds/cliff.yaml", seed=seed, duration_s=duration_s,
                log_dir=str(tmp_path / "logs"), rays_per_zone=16,
                sinks=[spy, view])  # fmt: skip
    assert s["reason"] == "duration", s
    assert sum(view.dropped.values()) == 0 and view.errors == 0
    return _read(path), spy, s


# the robot calibrates for ~12 s first and then drives ~0.5 m to where it sees the edge;
# the cliff's missing returns come at once, another kind later: the edge seen from the
# side, read as an object or (since the calibration weaves, with wider models) as a
# deviating zone not located ("unknown"); ``want_kinds``: "missing" and this many kinds
@pytest.mark.parametrize(
    ("seed", "duration_s", "want_kinds"),
    [
        (0, 18.0, 1),
        pytest.param(0, 26.0, 2, marks=pytest.mark.slow),
        pytest.param(1, 26.0, 2, marks=pytest.mark.slow),
        # seed 2: the edge is seen only as missing returns in the run (the final weave)
        pytest.param(2, 26.0, 1, marks=pytest.mark.slow),
    ],
)
def test_a_sim_runs_recording_shows_the_policys_map_and_zones(
    tmp_path, seed, duration_s, want_kinds
):
    import dataclasses

    from robot_app.commands.common import load_sim_config

    rows, spy, summary = _sim_recording(tmp_path, seed, duration_s)
    # the zones: drawn once, static, under the robot, from the run's config and cruise
    cfg = load_sim_config(ROOT / "configs/sim.yaml")
    want = geo.path_zones(dataclasses.asdict(cfg.policy), summary["cruise_mps"])
    (strips,) = _values(rows, "/map/robot/path_zones", "LineStrips2D:strips")
    labels = _values(rows, "/map/robot/path_zones", "LineStrips2D:labels")[0]
    assert labels == list(want)
    for got, w in zip(strips, want.values(), strict=True):
        assert np.allclose(np.array(got), np.stack([w[:, 0], -w[:, 1]], 1), atol=1e-6)
    # the map: each drawing is the policy's map read at that frame's time
    drawn = [(r["t_s"], r) for _, r in rows["/map/robot/local_map"] if "t_s" in r]
    assert len(drawn) >= 10
    kinds_seen = set()
    for t_ns, r in drawn:
        x, y, kinds, age = spy.maps[t_ns]
        pos = np.array(r.get("Points2D:positions") or np.zeros((0, 2))).reshape(-1, 2)
        assert np.allclose(pos, np.stack([x, -np.asarray(y)], 1), atol=1e-5)
        want_labels = [f"{geo.MAP_LABEL[k if k in geo.MAP_KINDS else 'unknown']} {a:.1f} s"
                       for k, a in zip(kinds, age, strict=True)]  # fmt: skip
        assert (r.get("Points2D:labels") or []) == want_labels
        kinds_seen |= set(kinds)
    assert "missing" in kinds_seen and len(kinds_seen) >= want_kinds, kinds_seen
    # drawn in the robot frame under the robot's transform, logged at the same times:
    # in simulation the policy's pose is the true pose, so a point drawn is where the
    # policy put it in the world
    poses = {r["t_s"]: r for q, r in rows["/map/robot"] if q is not None and "t_s" in r}
    assert set(t for t, _ in drawn) <= set(poses) | {drawn[0][0]}
