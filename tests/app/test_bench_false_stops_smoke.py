"""The false-stops benchmark (tests/benchmarks/bench_false_stops.py): its helpers, its
worlds, and (slow) a smoke run of its quick mode on one open floor."""

from __future__ import annotations

import importlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


def _bench():
    """The benchmark as a module importable by name (its process pool pickles its
    functions by module name)."""
    path = str(ROOT / "tests/benchmarks")
    if path not in sys.path:
        sys.path.insert(0, path)
    return importlib.import_module("bench_false_stops")


def test_floor_regions_match_the_floor_change_world():
    """Every square's centre and a point near each corner: the world's material there is
    the checkerboard's, and ``floor_region`` names that square; no two neighbouring
    squares (edge or corner) share a material."""
    from sim.world import load_world
    from sim.world_scene import build_scene

    b = _bench()
    world = load_world(b.FLOOR_WORLD)
    scene = build_scene(world)
    n, cell = b.FLOOR_CELLS, b.FLOOR_CELL_M
    pts, want = [], []
    for i in range(-n, n + 1):
        for j in range(-n, n + 1):
            for dx, dy in ((0, 0), (0.9, 0.9), (-0.9, 0.9), (0.9, -0.9), (-0.9, -0.9)):
                x, y = i * cell + dx, j * cell + dy
                pts.append((x, y))
                want.append(b.MATERIALS[(i + 2 * j) % 6])
                assert b.floor_region(x, y) == (i, j)
    top = scene.top_region(np.array(pts))
    got = [world.regions[k].material for k in top]
    assert got == want
    for i in range(-n, n):
        for j in range(-n, n):
            m = b.MATERIALS[(i + 2 * j) % 6]
            for di, dj in ((1, 0), (0, 1), (1, 1), (1, -1)):
                assert b.MATERIALS[(i + di + 2 * (j + dj)) % 6] != m
    assert b.floor_region((n + 1) * cell, 0.0) == "outer"
    assert all(np.isfinite(scene.surface_z(np.array([[55.0, -55.0], [-55.0, 55.0]]))))


def test_open_floor_worlds_are_one_material_with_far_edges():
    from sim.world import load_world

    b = _bench()
    for m in b.MATERIALS:
        w = load_world(b.BENCH / f"open_{m}.yaml")
        assert [r.material for r in w.regions] == [m]
        assert w.obstacles == []
        poly = w.regions[0].polygon
        assert np.min(np.abs(poly)) >= 50.0  # every edge >= 50 m from the start (0, 0)


def test_turn_worlds_end_in_one_edge_ahead_that_the_attribution_sees():
    """``--only turn``: one material, nothing on it, an edge 3 m ahead of the start (the
    others >= 50 m away); an avoidance facing it from 0.5 m counts as the edge's, one
    facing away from it as nothing (a false one)."""
    from sim.world import load_world

    b = _bench()
    for m in b.MATERIALS:
        path = b.BENCH / f"turn_{m}.yaml"
        w = load_world(path)
        assert [r.material for r in w.regions] == [m]
        assert w.obstacles == []
        poly = np.asarray(w.regions[0].polygon)
        assert np.max(poly[:, 0]) == pytest.approx(3.0, abs=1e-9)
        assert np.min(poly[:, 0]) <= -50 and np.min(np.abs(poly[:, 1])) >= 50
        geo = b.Geometry(str(path))
        facing = b.attribute(geo, (3.0 - 0.17 - 0.5, 0.0, 0.0))
        assert facing["what"] == "edge" and facing["distance_m"] == pytest.approx(0.5, abs=0.02)
        assert b.attribute(geo, (2.0, 0.0, np.pi))["what"] == "nothing"


def test_overrides_are_applied_and_unknown_keys_refused(tmp_path):
    import yaml

    from robot_app.commands.common import load_sim_config

    b = _bench()
    sets = b.parse_sets(["policy.enter_k=3", "detector.target_fpr=0.04"])
    path = b.write_config(ROOT / "configs/sim.yaml", sets, tmp_path, "v")
    cfg = load_sim_config(path)
    assert cfg.policy.enter_k == 3
    assert cfg.detector.target_fpr == pytest.approx(0.04, abs=1e-12)
    assert yaml.safe_load(path.read_text())["policy"]["clear_m"] == 3  # the rest kept
    with pytest.raises(SystemExit, match="policy"):
        b.write_config(
            ROOT / "configs/sim.yaml", b.parse_sets(["policy.no_such_key=1"]), tmp_path, "bad"
        )
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        b.parse_sets(["policy.enter_k"])
    label, extra = b.parse_variant("k3:policy.enter_k=3,policy.clear_m=4")
    assert label == "k3" and extra == [("policy.enter_k", 3), ("policy.clear_m", 4)]


@pytest.mark.slow
@pytest.mark.timeout(1200)  # a shared machine: minutes of wall time for 30 simulated s
def test_quick_open_floor_run_has_the_reported_structure(tmp_path):
    """``--quick --only open`` on one material: one run (half a simulated minute, of which
    calibration and fitting take ~8 s); its record and the summary have the figures the
    README quotes, consistent with each other."""
    b = _bench()
    out = tmp_path / "out"
    result = b.main(
        [
            "--quick",
            "--minutes",
            "0.5",
            "--only",
            "open",
            "--materials",
            "wood",
            "--detectors",
            "histogram",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    runs = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert len(runs) == 1
    r = runs[0]
    assert r["part"] == "open" and r["world_name"] == "open_wood"
    assert r["detector"] == "histogram" and r["duration_s"] == pytest.approx(30.0)
    # calibration and fitting take some of the half minute; the rest is driving
    assert 0.0 < r["driving_s"] < 30.0
    assert r["t_drive_s"] == pytest.approx(30.0 - r["driving_s"], abs=0.5)
    assert r["false_avoidances"] == r["avoid_entries"] - r["edge_entries"] >= 0
    assert r["edge_entries"] == 0  # the edges are 100 m away
    assert r["avoid_entries"] <= r["summary_avoidance_entries"]
    assert len(r["entries"]) == r["avoid_entries"]
    assert r["falls"] == [] and r["collisions"] == []
    g = result["open"]["base/histogram"]
    c = g["materials"]["wood"]
    assert c["runs"] == 1 and c["per_run"] == [r["false_avoidances"]]
    assert c["driving_min"] == pytest.approx(r["driving_s"] / 60.0, rel=1e-9)
    assert c["false_per_hour"] == pytest.approx(
        3600.0 * r["false_avoidances"] / r["driving_s"], rel=1e-9
    )
    assert g["false_per_hour"] == pytest.approx(c["false_per_hour"], rel=1e-9)
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["commit"] and summary["open"]["base/histogram"]["materials"]["wood"]
