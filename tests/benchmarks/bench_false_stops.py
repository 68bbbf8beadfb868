"""False stops benchmark (issue 18, "Measured"): false avoidances per hour on open floors,
how far the robot gets on a floor that changes every 2 m, incidents and detection
distances in the shipped worlds, and the trade-off between false stops and incidents.

Parts (``--only``; default all four):

- ``open``: one open floor per floor material (``configs/worlds/bench/open_*.yaml``,
  nothing on it, edges 100 m away: a 5.5 minute drive at cruise covers ~66 m),
  ``--seeds`` seeds x ``--minutes`` simulated minutes per detector. A run's false
  avoidances are its entries into the ``avoiding`` state (from the decisions'
  ``command.state``) after calibration and fitting; entries with a floor edge
  within ``EDGE_NEAR_M`` of the robot's front inside the sensors' horizontal field of view
  are counted apart (true, not false). Per hour of driving: driving time = the simulated
  time from the first decision that is neither ``calibrating`` nor ``fitting`` to the
  run's end. Also the stops (moving -> standing, as the app's counter counts them: an
  in-place turn is a stop).
- ``turn`` (not in the default parts): as ``open``, but each floor ends in a table edge
  3 m ahead of the start (``configs/worlds/bench/turn_*.yaml``): the robot turns there
  and drives on over the same floor at places and headings its calibration did not see
  (``open`` drives one straight line, the calibration's, for the whole run). The base
  config only (``--set``), not the ``--variant`` points.
- ``floors``: ``configs/worlds/bench/floor_changes.yaml``, a checkerboard of 2 m squares
  of the six floor materials centred on the start. A floor region is a square (or the
  outer floor); a new one is entered when the robot's centre (the true pose) is first in
  it. Reported per seed: the simulated time (from the run's start, and from the end of
  fitting) of the first entry into the 4th new region, or "not reached" within
  ``FLOORS_LIMIT_S``, and the number of new regions reached.
- ``worlds``: the shipped worlds (``configs/worlds/*.yaml``), ``--seeds`` x ``--minutes``:
  falls, collisions with objects of >= 2 cm, touches of lower objects, per 100 m; and the
  detection distance of each object type and of edges (see ``attribute`` for the
  approximation).
- ``tradeoff``: false avoidances per hour (``open``) against incidents per 100 m
  (``worlds``, falls + every collision, as ``bench_avoidance.py`` counts them) for every
  detector and every ``--variant``; a table, ``tradeoff.png`` and ``tradeoff.json``.

Config: ``configs/sim.yaml`` (or ``--config``) with ``--set KEY=VALUE`` applied to its
YAML (dotted keys, YAML values: ``--set policy.enter_k=3``), written to a temporary
file and read by the app's own loader, so a key the code does not know is refused as the
app refuses it. A ``--variant LABEL:KEY=VALUE[,KEY=VALUE...]`` adds more overrides on top
for one point of the trade-off (default variants: ``DEFAULT_VARIANTS``).

    .venv/bin/python tests/benchmarks/bench_false_stops.py --quick --only open
    .venv/bin/python tests/benchmarks/bench_false_stops.py --only open --seeds 4 --minutes 5 \\
        --detectors histogram --out /tmp/bfs
    .venv/bin/python tests/benchmarks/bench_false_stops.py --only tradeoff \\
        --variant 'k2:' --variant 'k3:policy.enter_k=3' --seeds 2 --minutes 3

Runs on a process pool (``--workers``, default 2) and prints a line as each run ends.
Results (``results.json``, one record per run, and the parts' summaries) go to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

DETECTORS = ("histogram", "peaks", "distances")
MATERIALS = ("white_paper", "patterned_carpet", "solid_carpet", "tile", "wood", "dark_floor")
PAPER_OBJECTS = (
    "bottle_cap",
    "cable",
    "chair",
    "fork",
    "glove",
    "sd_card",
    "tennis_ball",
    "wall",
)
BENCH = ROOT / "configs/worlds/bench"
FLOOR_WORLD = BENCH / "floor_changes.yaml"
FLOOR_CELL_M = 2.0  # the checkerboard's square (floor_changes.yaml)
FLOOR_CELLS = 5  # squares -5..5 each way; beyond: the outer floor
FLOORS_LIMIT_S = 300.0  # "the fourth new floor in under 5 simulated minutes"
FLOORS_TARGET = 4
EDGE_NEAR_M = 1.0  # an open-floor avoidance with an edge this near is not a false one
ATTRIBUTE_MAX_M = 1.5  # nearest object or edge further than this: nothing to avoid
NOT_DRIVING = ("calibrating", "fitting")
DEFAULT_VARIANTS = ("k2of3:", "k3of3:policy.enter_k=3")


# ---------------------------------------------------------------- config overrides


def parse_value(text: str) -> Any:
    import yaml

    return yaml.safe_load(text) if text.strip() else None


def parse_sets(items: list[str], where: str = "--set") -> list[tuple[str, Any]]:
    out = []
    for item in items:
        key, eq, value = item.partition("=")
        if not eq or not key.strip():
            raise SystemExit(f"{where} {item!r}: expected KEY=VALUE (e.g. policy.enter_k=3)")
        out.append((key.strip(), parse_value(value)))
    return out


def parse_variant(text: str) -> tuple[str, list[tuple[str, Any]]]:
    label, colon, rest = text.partition(":")
    if not colon or not label:
        raise SystemExit(f"--variant {text!r}: expected LABEL:KEY=VALUE[,KEY=VALUE...]")
    sets = [s for s in rest.split(",") if s.strip()]
    return label, parse_sets(sets, f"--variant {label}")


def write_config(base: Path, sets: list[tuple[str, Any]], out_dir: Path, label: str) -> Path:
    """``base`` with ``sets`` applied (dotted keys), as a new YAML file, checked by the
    app's loader here so that a bad key fails once, before any run."""
    import yaml

    from drivers.errors import ConfigError
    from robot_app.commands.common import load_sim_config

    doc = yaml.safe_load(base.read_text()) or {}
    for key, value in sets:
        node = doc
        parts = key.split(".")
        for p in parts[:-1]:
            child = node.setdefault(p, {})
            if not isinstance(child, dict):
                raise SystemExit(f"--set {key}: {p!r} in {base} is not a mapping")
            node = child
        node[parts[-1]] = value
    path = out_dir / f"config_{label}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    try:
        load_sim_config(path)
    except ConfigError as e:
        raise SystemExit(f"variant {label!r}: the app refuses the config: {e}") from None
    return path


def variant_config(sets: list[tuple[str, Any]], label: str, base: Path | None = None):
    """The ``AppConfig`` of ``base`` (``configs/sim.yaml``) with ``sets`` applied, through
    ``write_config`` and the app's own loader (for benchmarks that run in-process)."""
    from robot_app.commands.common import load_sim_config

    with tempfile.TemporaryDirectory() as tmp:
        path = write_config(base or ROOT / "configs/sim.yaml", sets, Path(tmp), label)
        return load_sim_config(path)


# ---------------------------------------------------------------- geometry of a run


class Geometry:
    """What the analysis needs of a world: the floor (for edges) and every obstacle's
    footprint (for what an avoidance was about)."""

    def __init__(self, world_path: str) -> None:
        import pymunk

        from drivers.tmf8820.zones import H_EDGES_DEG
        from sim.space import footprint
        from sim.world import load_world
        from sim.world_scene import build_scene

        self.world = load_world(world_path)
        self.scene = build_scene(self.world)
        self.radius_m = self.world.robot.radius_m
        self.clearance_m = self.world.robot.clearance_m
        mounts = self.world.sensors or []
        yaws = [abs(m.yaw_deg) for m in mounts] or [30.0]
        # the sensors' combined horizontal field of view, about the heading
        self.half_fov_rad = math.radians(max(yaws) + float(max(abs(h) for h in H_EDGES_DEG)))
        # parts wholly above the sensors cannot be what they saw (a chair's seat): only the
        # parts starting below the highest sensor count, their outline below that height
        top_m = max((m.position[2] for m in mounts), default=0.10)
        body = pymunk.Space().static_body
        self.shapes = []
        for ob in self.world.obstacles:
            for p in ob.parts:
                if p.bottom_m() >= top_m:
                    continue
                s = footprint(body, p, 0.0, top_m)
                if s is not None:
                    s.cache_bb()
                    self.shapes.append((ob, s))

    def front(self, pose) -> tuple[float, float, float]:
        x, y, yaw = pose
        return x + self.radius_m * math.cos(yaw), y + self.radius_m * math.sin(yaw), yaw

    def edge_distance(self, pose, max_m: float = ATTRIBUTE_MAX_M) -> float | None:
        """Distance from the robot's front to the nearest point inside the field of view
        where the floor ends, drops or rises by more than the clearance (1 cm samples)."""
        import numpy as np

        fx, fy, yaw = self.front(pose)
        ang = yaw + np.linspace(-self.half_fov_rad, self.half_fov_rad, 31)
        r = np.arange(0.0, max_m + 1e-9, 0.01)
        xy = np.stack(
            [
                (fx + np.outer(np.cos(ang), r)).ravel(),
                (fy + np.outer(np.sin(ang), r)).ravel(),
            ],
            axis=1,
        )
        z = self.scene.surface_z(xy)
        bad = ~np.isfinite(z) | (np.abs(np.nan_to_num(z, nan=-1.0)) > self.clearance_m)
        if not bad.any():
            return None
        rr = np.tile(r, len(ang))
        return float(rr[bad].min())

    def nearest_object(self, pose, max_m: float = ATTRIBUTE_MAX_M):
        """``(obstacle, distance_m)`` of the nearest obstacle footprint whose nearest point
        is inside the field of view and within ``max_m`` of the robot's front, or None."""
        fx, fy, yaw = self.front(pose)
        best = None
        for ob, s in self.shapes:
            q = s.point_query((fx, fy))
            d = max(float(q.distance), 0.0)
            if d > max_m or (best is not None and d >= best[1]):
                continue
            px, py = q.point.x, q.point.y
            if d > 1e-6:
                bearing = math.atan2(py - fy, px - fx) - yaw
                bearing = math.atan2(math.sin(bearing), math.cos(bearing))
                if abs(bearing) > self.half_fov_rad:
                    # nearest point outside the view: a convex outline that reaches into
                    # the view is nearest there on one of the view's two edges
                    d = self._edge_hit(s, fx, fy, yaw, max_m)
                    if d is None or (best is not None and d >= best[1]):
                        continue
            best = (ob, d)
        return best

    def _edge_hit(self, shape, fx, fy, yaw, max_m) -> float | None:
        hits = []
        for a in (yaw - self.half_fov_rad, yaw + self.half_fov_rad):
            end = (fx + max_m * math.cos(a), fy + max_m * math.sin(a))
            q = shape.segment_query((fx, fy), end, 0.0)
            if q is not None:  # pymunk: None when the segment misses the shape
                hits.append(q.alpha * max_m)
        return min(hits) if hits else None


def attribute(geo: Geometry, pose) -> dict[str, Any]:
    """What an avoidance that starts at ``pose`` is about, approximately: the nearest of
    (an obstacle footprint, a floor edge) within the sensors' combined horizontal field of
    view (the mounts' largest yaw + the zones' half-width about the heading, from the
    robot's front point, i.e. the centre + radius along the heading, which is where the
    sensors sit) and ``ATTRIBUTE_MAX_M``; else nothing (a false avoidance). The distance
    is the horizontal one from the front point to the footprint's nearest point (the
    sensors look down at the floor: they see an object's base ~0.1-0.5 m ahead). Only the
    parts of obstacles that start below the highest sensor count (a chair's legs, not its
    seat). The true pose of the decision that enters ``avoiding`` is used, so the distance
    includes the frames the decision rule waited for (enter_k of enter_n)."""
    obj = geo.nearest_object(pose)
    edge = geo.edge_distance(pose)
    if obj is None and edge is None:
        return {"what": "nothing", "name": None, "distance_m": None}
    if obj is not None and (edge is None or obj[1] <= edge):
        ob, d = obj
        return {"what": ob.type, "name": ob.name, "distance_m": d, "height_m": ob.height_m()}
    return {"what": "edge", "name": "edge", "distance_m": edge}


def floor_region(x: float, y: float) -> tuple[int, int] | str:
    i, j = round(x / FLOOR_CELL_M), round(y / FLOOR_CELL_M)
    if abs(i) > FLOOR_CELLS or abs(j) > FLOOR_CELLS:
        return "outer"
    return (int(i), int(j))


# ---------------------------------------------------------------- one run


def run_one(job: dict[str, Any]) -> dict[str, Any]:
    """One simulated session, analysed in the worker (the decisions stay here)."""
    from robot_app.commands.common import load_sim_config
    from robot_app.sim_run import run_sim

    t_wall = time.monotonic()
    cfg = load_sim_config(Path(job["config"]))
    with tempfile.TemporaryDirectory() as logs:
        s = run_sim(
            cfg,
            world_path=job["world"],
            seed=job["seed"],
            duration_s=job["duration_s"],
            log_dir=logs,
            detector=job["detector"],
            rays_per_zone=job["rays"],
            keep_decisions=True,
        )
    decisions = s.pop("_decisions")
    keys = ("part", "world", "seed", "detector", "variant", "duration_s", "code_commit")
    out = {k: job.get(k) for k in keys}
    out["world_name"] = s["world"]
    out["reason"] = s["reason"]
    out["sim_time_s"] = float(s["sim_time_s"])
    out["distance_m"] = float(s["distance_m"])
    out["summary_avoidance_entries"] = int(s["avoidance_entries"])
    out["summary_stops"] = int(s["stops"])
    out["falls"] = s["falls"]
    out["collisions"] = s["collisions"]
    t_drive = next((d.t_s for d in decisions if d.command.state not in NOT_DRIVING), None)
    t_end = decisions[-1].t_s if decisions else 0.0
    out["t_drive_s"] = t_drive
    out["driving_s"] = 0.0 if t_drive is None else max(0.0, t_end - t_drive)
    geo = Geometry(job["world"]) if job["part"] in ("open", "turn", "worlds") else None
    entries, stops, learn = [], 0, 0
    prev_state, prev_moving = None, None
    regions: list[tuple[Any, float]] = []
    seen: set = set()
    for d in decisions:
        st = d.command.state
        moving = abs(d.command.v_mps) > 1e-9
        driving = t_drive is not None and d.t_s >= t_drive
        if driving and st == "avoiding" and prev_state != "avoiding":
            e = {"t_s": d.t_s, "reason": d.command.reason}
            if d.pose is not None and geo is not None:
                e["pose"] = [round(v, 4) for v in d.pose]
                e.update(attribute(geo, d.pose))
            entries.append(e)
        if driving and prev_moving is True and not moving and st != "fitting":
            stops += 1
        if driving and st == "learning" and prev_state != "learning":
            learn += 1  # on an open floor a false one: it slows, drives on, stops to fit
        if job["part"] == "floors" and d.pose is not None:
            reg = floor_region(d.pose[0], d.pose[1])
            if not seen:
                seen.add(reg)  # the start region
            elif reg not in seen:
                seen.add(reg)
                regions.append((reg, d.t_s))
        prev_state, prev_moving = st, moving
    poses = [d.pose for d in decisions if d.pose is not None]
    if poses:  # how far from the start the robot got (a check on the region counts)
        x0, y0 = poses[0][0], poses[0][1]
        out["max_from_start_m"] = max(math.hypot(p[0] - x0, p[1] - y0) for p in poses)
    out["avoid_entries"] = len(entries)
    out["stops"] = stops
    out["learn_entries"] = learn
    out["entries"] = entries
    if job["part"] in ("open", "turn"):
        out["edge_entries"] = sum(
            1 for e in entries if e.get("what") == "edge" and e["distance_m"] <= EDGE_NEAR_M
        )
        out["false_avoidances"] = out["avoid_entries"] - out["edge_entries"]
    if job["part"] == "floors":
        out["new_regions"] = [[str(r), t] for r, t in regions]
        out["n_new_regions"] = len(regions)
        hit = regions[FLOORS_TARGET - 1][1] if len(regions) >= FLOORS_TARGET else None
        out["t_4th_s"] = hit if hit is not None and hit <= FLOORS_LIMIT_S else None
        out["t_4th_after_fit_s"] = (
            None if out["t_4th_s"] is None or t_drive is None else out["t_4th_s"] - t_drive
        )
    out["wall_s"] = time.monotonic() - t_wall
    return out


# ---------------------------------------------------------------- reports


def _per_hour(n: float, seconds: float) -> float:
    return 3600.0 * n / seconds if seconds > 0 else float("nan")


def open_summary(runs: list[dict], prefix: str = "open") -> dict[str, Any]:
    """Per (variant, detector): per material and overall false avoidances per hour
    (the worlds ``{prefix}_{material}``)."""
    out: dict[str, Any] = {}
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["variant"], r["detector"])].append(r)
    for (variant, det), rs in sorted(groups.items()):
        per_mat = {}
        for m in MATERIALS:
            mr = [r for r in rs if r["world_name"] == f"{prefix}_{m}"]
            if not mr:
                continue
            hours = sum(r["driving_s"] for r in mr)
            per_mat[m] = {
                "runs": len(mr),
                "driving_min": hours / 60.0,
                "false_avoidances": sum(r["false_avoidances"] for r in mr),
                "edge_avoidances": sum(r["edge_entries"] for r in mr),
                "stops": sum(r["stops"] for r in mr),
                "learnings": sum(r.get("learn_entries", 0) for r in mr),
                "false_per_hour": _per_hour(sum(r["false_avoidances"] for r in mr), hours),
                "stops_per_hour": _per_hour(sum(r["stops"] for r in mr), hours),
                "max_run_per_hour": max(
                    _per_hour(r["false_avoidances"], r["driving_s"]) for r in mr
                ),
                "per_run": [r["false_avoidances"] for r in mr],
                "distance_m": sum(r["distance_m"] for r in mr),
                "incidents": sum(len(r["falls"]) + len(r["collisions"]) for r in mr),
            }
        secs = sum(r["driving_s"] for r in rs)
        out[f"{variant}/{det}"] = {
            "variant": variant,
            "detector": det,
            "materials": per_mat,
            "driving_min": secs / 60.0,
            "false_per_hour": _per_hour(sum(r["false_avoidances"] for r in rs), secs),
            "stops_per_hour": _per_hour(sum(r["stops"] for r in rs), secs),
            "max_run_per_hour": max(_per_hour(r["false_avoidances"], r["driving_s"]) for r in rs),
            "learnings": sum(r.get("learn_entries", 0) for r in rs),
        }
    return out


def print_open(summary: dict[str, Any], title: str | None = None) -> None:
    print(title or "\n(a) open floors: false avoidances per hour of driving (after calibration);"
          "\n    learn: floors 'learned' on the one clear floor (a slow drive and a stop to fit)")
    print(
        f"{'variant/detector':>22} {'material':>17} {'runs':>4} {'drive min':>9} "
        f"{'false':>5} {'per h':>7} {'max run/h':>9} {'stops/h':>8} {'edge':>4} {'learn':>5}"
        "  per run"
    )
    for key, g in summary.items():
        for m, c in g["materials"].items():
            print(
                f"{key:>22} {m:>17} {c['runs']:4d} {c['driving_min']:9.1f} "
                f"{c['false_avoidances']:5d} {c['false_per_hour']:7.1f} "
                f"{c['max_run_per_hour']:9.1f} {c['stops_per_hour']:8.1f} "
                f"{c['edge_avoidances']:4d} {c['learnings']:5d}  {c['per_run']}"
            )
        print(
            f"{key:>22} {'OVERALL':>17} {'':4} {g['driving_min']:9.1f} {'':5} "
            f"{g['false_per_hour']:7.1f} {g['max_run_per_hour']:9.1f} {g['stops_per_hour']:8.1f}"
            f" {'':4} {g['learnings']:5d}"
        )


def floors_summary(runs: list[dict]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["variant"], r["detector"])].append(r)
    for (variant, det), rs in sorted(groups.items()):
        out[f"{variant}/{det}"] = {
            "variant": variant,
            "detector": det,
            "seeds": [
                {
                    "seed": r["seed"],
                    "t_4th_s": r["t_4th_s"],
                    "t_4th_after_fit_s": r["t_4th_after_fit_s"],
                    "n_new_regions": r["n_new_regions"],
                    "sim_time_s": r["sim_time_s"],
                    "avoid_entries": r["avoid_entries"],
                    "max_from_start_m": r.get("max_from_start_m"),
                    "distance_m": r["distance_m"],
                    "reason": r["reason"],
                }
                for r in sorted(rs, key=lambda r: r["seed"])
            ],
            "all_reached": all(r["t_4th_s"] is not None for r in rs),
        }
    return out


def print_floors(summary: dict[str, Any]) -> None:
    print(
        f"\n(b) floor changes every {FLOOR_CELL_M:g} m: time to the {FLOORS_TARGET}th new floor "
        f"(limit {FLOORS_LIMIT_S:g} s)"
    )
    for key, g in summary.items():
        for s in g["seeds"]:
            t = "not reached" if s["t_4th_s"] is None else f"{s['t_4th_s']:.1f} s"
            after = (
                ""
                if s["t_4th_after_fit_s"] is None
                else f" ({s['t_4th_after_fit_s']:.1f} s after fit)"
            )
            print(
                f"{key:>22} seed {s['seed']}: {t}{after}; new floors reached: "
                f"{s['n_new_regions']} in {s['sim_time_s']:.0f} s; avoidances {s['avoid_entries']}; "
                f"{s['distance_m']:.1f} m driven, at most {s['max_from_start_m'] or 0:.2f} m from "
                f"the start; {s['reason']}"
            )


def worlds_summary(runs: list[dict]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    groups: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for r in runs:
        groups[(r["variant"], r["detector"])].append(r)
    for (variant, det), rs in sorted(groups.items()):
        dist = sum(r["distance_m"] for r in rs)
        falls = [f for r in rs for f in r["falls"]]
        coll = [c for r in rs for c in r["collisions"]]
        tall = [c for c in coll if c.get("height_m") is None or c["height_m"] >= 0.02]
        touch = [c for c in coll if c not in tall]
        first: dict[tuple, float] = {}  # (world, seed, obstacle) -> first detection distance
        for r in rs:
            for e in r["entries"]:
                if e.get("distance_m") is None:
                    continue
                k = (r["world"], r["seed"], e["name"] if e["what"] != "edge" else "edge", e["what"])
                if k not in first:  # an edge: the first avoidance of any edge in the run
                    first[k] = e["distance_m"]
        by_type: dict[str, list[float]] = defaultdict(list)
        for (_, _, _, what), d in first.items():
            by_type[what].append(d)
        detection = {
            t: {
                "n": len(v),
                "median_m": sorted(v)[len(v) // 2],
                "min_m": min(v),
                "max_m": max(v),
            }
            for t, v in sorted(by_type.items())
        }
        nothing = sum(1 for r in rs for e in r["entries"] if e.get("what") == "nothing")
        out[f"{variant}/{det}"] = {
            "variant": variant,
            "detector": det,
            "runs": len(rs),
            "distance_m": dist,
            "falls": len(falls),
            "collisions": len(coll),
            "collisions_ge_2cm": len(tall),
            "touches_lt_2cm": len(touch),
            "incidents_per_100m": 100.0 * (len(falls) + len(coll)) / max(dist, 1e-9),
            "incidents_ge_2cm_per_100m": 100.0 * (len(falls) + len(tall)) / max(dist, 1e-9),
            "avoidances": sum(r["avoid_entries"] for r in rs),
            "avoidances_with_nothing_near": nothing,
            "detection": detection,
            "incidents": [
                {"world": r["world_name"], "seed": r["seed"], **i}
                for r in rs
                for i in r["falls"] + r["collisions"]
            ],
        }
    return out


def print_worlds(summary: dict[str, Any]) -> None:
    print("\n(c) shipped worlds: incidents and detection distances (front of robot to footprint)")
    print(
        f"{'variant/detector':>22} {'runs':>4} {'dist m':>7} {'falls':>5} {'coll>=2cm':>9} "
        f"{'touch<2cm':>9} {'incid/100m':>10} {'avoid':>5} {'nothing':>7}"
    )
    for key, g in summary.items():
        print(
            f"{key:>22} {g['runs']:4d} {g['distance_m']:7.1f} {g['falls']:5d} "
            f"{g['collisions_ge_2cm']:9d} {g['touches_lt_2cm']:9d} {g['incidents_per_100m']:10.2f} "
            f"{g['avoidances']:5d} {g['avoidances_with_nothing_near']:7d}"
        )
    for key, g in summary.items():
        cells = [
            f"{t} n={v['n']} med {v['median_m']:.2f} [{v['min_m']:.2f}-{v['max_m']:.2f}]"
            for t, v in g["detection"].items()
        ]
        print(f"{key:>22} detection m: " + "; ".join(cells))
        missing = [t for t in (*PAPER_OBJECTS, "edge") if t not in g["detection"]]
        if missing:
            print(f"{'':>22} no avoidance attributed to: {', '.join(missing)}")
        for i in g["incidents"]:
            print(
                f"{'':>22} incident: {i['world']} seed {i['seed']} {i['type']} "
                f"h={i.get('height_m')} {i.get('name', '')}"
            )


def tradeoff(open_s: dict, worlds_s: dict, out_dir: Path | None) -> list[dict]:
    rows = []
    for key, w in worlds_s.items():
        o = open_s.get(key)
        if o is None:
            continue
        rows.append(
            {
                "variant": w["variant"],
                "detector": w["detector"],
                "false_per_hour": o["false_per_hour"],
                "max_run_per_hour": o["max_run_per_hour"],
                "stops_per_hour": o["stops_per_hour"],
                "open_driving_min": o["driving_min"],
                "incidents_per_100m": w["incidents_per_100m"],
                "incidents_ge_2cm_per_100m": w["incidents_ge_2cm_per_100m"],
                "worlds_distance_m": w["distance_m"],
            }
        )
    print(
        "\n(d) trade-off: false avoidances per hour (open floors) vs incidents per 100 m (worlds)"
    )
    print(
        f"{'variant':>14} {'detector':>10} {'false/h':>8} {'max run/h':>9} {'stops/h':>8} "
        f"{'incid/100m':>10} {'>=2cm/100m':>10} {'open min':>8} {'world m':>8}"
    )
    for r in rows:
        print(
            f"{r['variant']:>14} {r['detector']:>10} {r['false_per_hour']:8.1f} "
            f"{r['max_run_per_hour']:9.1f} {r['stops_per_hour']:8.1f} {r['incidents_per_100m']:10.2f} "
            f"{r['incidents_ge_2cm_per_100m']:10.2f} {r['open_driving_min']:8.1f} "
            f"{r['worlds_distance_m']:8.1f}"
        )
    if out_dir is not None and rows:
        (out_dir / "tradeoff.json").write_text(json.dumps(rows, indent=1))
        plot_tradeoff(rows, out_dir / "tradeoff.png")
    return rows


def plot_tradeoff(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    markers = dict(zip(DETECTORS, ("o", "s", "^"), strict=True))
    for det in DETECTORS:
        rs = [r for r in rows if r["detector"] == det]
        if not rs:
            continue
        xs = [max(r["false_per_hour"], 1e-2) for r in rs]
        ys = [r["incidents_per_100m"] for r in rs]
        ax.plot(xs, ys, marker=markers[det], linestyle="-", label=det)
        for r, x, y in zip(rs, xs, ys, strict=True):
            ax.annotate(r["variant"], (x, y), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlabel("false avoidances per hour of driving (open floors; 0 drawn at 0.01)")
    ax.set_ylabel("incidents per 100 m (shipped worlds)")
    ax.axvline(1.0, color="grey", linestyle=":", linewidth=1, label="goal: 1 per hour")
    ax.set_ylim(bottom=0.0, top=max(0.1, 1.2 * max(r["incidents_per_100m"] for r in rows)))
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------- main


def _commit(*paths: str) -> str:
    """HEAD's short hash, or (``paths``) that of the last commit that changed them."""
    cmd = ["git", "-C", str(ROOT), "log", "-1", "--format=%h", "--", *paths]
    try:
        return subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


CODE_PATHS = ("robot_app", "sim", "drivers", "configs/sim.yaml")


def build_jobs(args, configs: dict[str, Path]) -> list[dict]:
    parts = args.only
    duration = 60.0 * args.minutes
    worlds = args.worlds or sorted(str(p) for p in (ROOT / "configs/worlds").glob("*.yaml"))
    materials = args.materials or list(MATERIALS)
    jobs = []

    def add(part, world, seed, det, label, dur):
        jobs.append(
            {
                "part": part,
                "world": str(world),
                "seed": seed,
                "detector": det,
                "variant": label,
                "duration_s": dur,
                "rays": args.rays,
                "config": str(configs[label]),
                "code_commit": args.code_commit,
            }
        )

    def seeds(n):
        return range(args.first_seed, args.first_seed + (args.seeds if n is None else n))

    # part by part (open floors first: the key figure), and within a part seed by seed,
    # so that a benchmark cut short has whole seeds, every material and detector alike
    labels = list(configs) if "tradeoff" in parts else [args.base_label]
    for label in labels:
        floors = []  # the one-material worlds: open floors, and those ending in an edge
        if "open" in parts or "tradeoff" in parts:
            floors.append("open")
        if "turn" in parts and label == args.base_label:
            floors.append("turn")
        for part in floors:
            for s in seeds(None):
                for det in args.detectors:
                    for m in materials:
                        add(part, BENCH / f"{part}_{m}.yaml", s, det, label, duration)
        if "floors" in parts and label == args.base_label:
            for s in seeds(args.floors_seeds):
                for det in args.detectors:
                    add("floors", FLOOR_WORLD, s, det, label, args.floors_minutes * 60.0)
        if "worlds" in parts or "tradeoff" in parts:
            for s in seeds(args.world_seeds):
                for det in args.detectors:
                    for w in worlds:
                        add("worlds", w, s, det, label, args.world_minutes * 60.0)
    return jobs


def main(argv: list[str] | None = None) -> dict[str, Any]:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=4)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--floors-seeds", type=int, default=None, help="(b)'s seeds (default --seeds)")
    ap.add_argument("--world-seeds", type=int, default=None, help="(c)'s seeds (default --seeds)")
    ap.add_argument(
        "--minutes",
        type=float,
        default=None,
        help="simulated minutes per open-floor run (5; --quick: 1)",
    )
    ap.add_argument(
        "--world-minutes",
        type=float,
        default=None,
        help="per shipped-world run (default --minutes)",
    )
    ap.add_argument(
        "--floors-minutes",
        type=float,
        default=FLOORS_LIMIT_S / 60.0,
        help="per floor-change run (default 5: the goal's limit)",
    )
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--rays", type=int, default=256)
    ap.add_argument("--detectors", nargs="*", default=list(DETECTORS), choices=DETECTORS)
    ap.add_argument("--materials", nargs="*", default=None, choices=MATERIALS)
    ap.add_argument("--worlds", nargs="*", default=None, help="world files (default: all shipped)")
    ap.add_argument(
        "--only",
        nargs="*",
        default=["open", "floors", "worlds", "tradeoff"],
        choices=["open", "turn", "floors", "worlds", "tradeoff"],
    )
    ap.add_argument("--config", type=Path, default=ROOT / "configs/sim.yaml")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="sets")
    ap.add_argument(
        "--variant",
        action="append",
        default=None,
        metavar="LABEL:KEY=VALUE[,...]",
        help=f"a trade-off point, on top of --set (default: {' '.join(DEFAULT_VARIANTS)})",
    )
    ap.add_argument("--base-label", default="base", help="the label of --set alone")
    ap.add_argument("--quick", action="store_true", help="smoke test: 1 seed, 1 minute")
    ap.add_argument("--out", type=Path, default=None, help="folder for the JSON and the plot")
    ap.add_argument(
        "--from-runs",
        type=Path,
        nargs="*",
        default=None,
        metavar="JSONL",
        help="report on the runs of earlier runs.jsonl files instead of running",
    )
    args = ap.parse_args(argv)
    if args.quick:  # one seed, one minute (unless --minutes says otherwise)
        args.seeds, args.floors_minutes = 1, 1.0
        args.minutes = args.minutes or 1.0
        args.floors_seeds = args.world_seeds = 1
        args.world_minutes = args.world_minutes or args.minutes
    args.minutes = args.minutes or 5.0
    if args.world_minutes is None:
        args.world_minutes = args.minutes
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix="bench_false_stops_"))
    sets = parse_sets(args.sets)
    configs = {args.base_label: write_config(args.config, sets, tmp, args.base_label)}
    if "tradeoff" in args.only:
        configs = {}
        for text in args.variant or DEFAULT_VARIANTS:
            label, extra = parse_variant(text)
            configs[label] = write_config(args.config, sets + extra, tmp, label)
        if args.base_label not in configs:
            args.base_label = next(iter(configs))
    runs: list[dict] = []
    wall: dict[str, float] = defaultdict(float)
    if args.from_runs is not None:  # report only
        jobs = []
        for path in args.from_runs:
            runs += [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
        for r in runs:
            wall[r["part"]] += r["wall_s"]
        labels = sorted({r["variant"] for r in runs})
        if labels and args.base_label not in labels:
            args.base_label = labels[0]
    else:
        args.code_commit = _commit(*CODE_PATHS)
        jobs = build_jobs(args, configs)
    meta = {
        "date_utc": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "commit": _commit(),
        "code_commit": _commit(*CODE_PATHS),  # the last change to the code measured
        "command": " ".join(
            [Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]
        ),
        "configs": {k: str(v) for k, v in configs.items()},
        "sets": args.sets,
    }
    print(
        f"{len(jobs)} runs to do on {args.workers} workers, {len(runs)} read; "
        f"commit {meta['commit']} (code {meta['code_commit']}); {meta['date_utc']}",
        file=sys.stderr,
        flush=True,
    )
    t0 = time.monotonic()
    jsonl = None if args.out is None or not jobs else (args.out / "runs.jsonl").open("a")
    with ProcessPoolExecutor(args.workers) as pool:
        futures = [pool.submit(run_one, j) for j in jobs]
        for i, f in enumerate(as_completed(futures), 1):
            r = f.result()
            runs.append(r)
            wall[r["part"]] += r["wall_s"]
            if jsonl is not None:  # as it goes: a cut-short benchmark keeps its runs
                jsonl.write(json.dumps(r, default=str) + "\n")
                jsonl.flush()
            extra = ""
            if r["part"] in ("open", "turn"):
                extra = f"false {r['false_avoidances']}, edge {r['edge_entries']}"
            elif r["part"] == "floors":
                extra = f"new floors {r['n_new_regions']}, 4th at {r['t_4th_s']}"
            else:
                extra = f"falls {len(r['falls'])}, collisions {len(r['collisions'])}"
            print(
                f"[{i}/{len(jobs)}] {r['part']:>6} {r['world_name']:>22} seed {r['seed']:2d} "
                f"{r['detector']:>9} {r['variant']:>8}: {r['distance_m']:6.2f} m, "
                f"drive {r['driving_s']:5.0f} s, avoid {r['avoid_entries']}, {extra}; "
                f"{r['reason']} ({r['wall_s']:.0f} s wall, {time.monotonic() - t0:.0f} s total)",
                file=sys.stderr,
                flush=True,
            )
    if jsonl is not None:
        jsonl.close()
    meta["wall_s"] = time.monotonic() - t0
    meta["worker_wall_s_by_part"] = dict(wall)
    result: dict[str, Any] = {"meta": meta}
    base = [r for r in runs if r["variant"] == args.base_label]
    if "open" in args.only:
        result["open"] = open_summary([r for r in base if r["part"] == "open"])
        print_open(result["open"])
    if "turn" in args.only:
        result["turn"] = open_summary([r for r in base if r["part"] == "turn"], prefix="turn")
        print_open(
            result["turn"],
            "\n(a') open floors with one table edge 3 m ahead (turn_*.yaml): false avoidances "
            "per hour of driving;\n    avoidances with the edge within "
            f"{EDGE_NEAR_M:g} m in view are counted apart (edge)",
        )
    if "floors" in args.only:
        result["floors"] = floors_summary([r for r in runs if r["part"] == "floors"])
        print_floors(result["floors"])
    if "worlds" in args.only:
        result["worlds"] = worlds_summary([r for r in base if r["part"] == "worlds"])
        print_worlds(result["worlds"])
    if "tradeoff" in args.only:
        open_all = open_summary([r for r in runs if r["part"] == "open"])
        worlds_all = worlds_summary([r for r in runs if r["part"] == "worlds"])
        result["tradeoff"] = tradeoff(open_all, worlds_all, args.out)
    print(
        f"\n{len(runs)} runs, {meta['wall_s']:.0f} s wall on {args.workers} workers; "
        "worker seconds by part: "
        + ", ".join(f"{k} {v:.0f}" for k, v in wall.items())
        + f"; commit {meta['commit']} (code {meta['code_commit']})"
    )
    if args.out is not None:
        (args.out / "results.json").write_text(json.dumps({**result, "runs": runs}, default=str))
        (args.out / "summary.json").write_text(json.dumps(result, indent=1, default=str))
    return result


if __name__ == "__main__":
    main()
