"""The ray caster's floor faces and meshes."""

import numpy as np
import pytest

from sim.geometry import Scene, _triangles


def _floor(step_z: float, x0: float, x1: float, below: bool = False) -> Scene:
    s = Scene()
    s.regions.append(
        (0.0, np.array([[-1, -1], [2, -1], [2, 1], [-1, 1]], float), s.material_index("wood"))
    )
    s.regions.append(
        (step_z, np.array([[x0, -1], [x1, -1], [x1, 1], [x0, 1]], float), s.material_index("tile"))
    )
    if below:
        s.below = (-0.75, s.material_index("wood"))
    return s


def _ray(down_deg: float, z0: float = 0.10):
    a = np.radians(down_deg)
    return np.array([[0.0, 0.0, z0]]), np.array([[np.cos(a), 0.0, -np.sin(a)]])


def test_a_ray_into_a_divot_hits_its_far_wall():
    # 10 cm up, 15 deg down: the ray crosses z = 0 at x = 0.373, inside the divot
    o, d = _ray(15.0)
    h = _floor(-0.03, 0.33, 0.40).cast(o, d)
    p = o[0] + h.t[0] * d[0]
    assert np.isfinite(h.t[0])
    assert p[0] == pytest.approx(0.40) and -0.03 < p[2] < 0.0
    np.testing.assert_allclose(h.normal[0], [-1.0, 0.0, 0.0], atol=1e-12)
    assert h.material[0] == 0  # the wall is the higher side's surface (the floor around)


def test_a_raised_region_has_a_near_face():
    o, d = _ray(15.0)
    h = _floor(0.05, 0.30, 0.60).cast(o, d)
    p = o[0] + h.t[0] * d[0]
    assert p[0] == pytest.approx(0.30) and 0.0 < p[2] < 0.05
    np.testing.assert_allclose(h.normal[0], [-1.0, 0.0, 0.0], atol=1e-12)
    assert h.material[0] == 1  # the step's own material
    # a steeper ray lands on the floor before the step; a ray over it lands on its top
    o2, d2 = _ray(40.0)
    assert (o2 + _floor(0.05, 0.30, 0.60).cast(o2, d2).t[0] * d2)[0, 2] == pytest.approx(0.0)
    o3, d3 = _ray(15.0, z0=0.20)  # crosses z = 0.05 at x = 0.56, on the step
    assert (o3 + _floor(0.05, 0.30, 0.60).cast(o3, d3).t[0] * d3)[0, 2] == pytest.approx(0.05)


def test_faces_that_look_away_are_not_hit():
    # a sensor above a table looks past its edge: the table's side faces away, the ray
    # lands on the floor below
    s = Scene()
    s.regions.append((0.0, np.array([[-1, -1], [0.3, -1], [0.3, 1], [-1, 1]], float), 0))
    s.materials += ["wood", "tile"]
    s.below = (-0.75, 1)
    o, d = _ray(15.0)
    h = s.cast(o, d)
    assert (o + h.t[0] * d)[0, 2] == pytest.approx(-0.75) and h.material[0] == 1


def test_many_rays_into_a_divot_match_a_dense_march():
    # every ray's first hit equals the first point where a fine march goes below the surface
    rng = np.random.default_rng(3)
    s = _floor(-0.03, 0.25, 0.32)
    n = 400
    a = np.radians(rng.uniform(5, 40, n))
    yaw = rng.uniform(-0.3, 0.3, n)
    d = np.stack([np.cos(a) * np.cos(yaw), np.cos(a) * np.sin(yaw), -np.sin(a)], 1)
    o = np.tile([0.0, 0.0, 0.10], (n, 1))
    h = s.cast(o, d)
    ts = np.arange(0, 1.5, 2e-4)
    pts = o[:, None] + ts[None, :, None] * d[:, None]
    z, _ = s._heights(pts.reshape(-1, 2 + 1)[:, :2])
    under = pts[..., 2] < z.reshape(n, -1)
    t_march = ts[np.argmax(under, axis=1)]
    np.testing.assert_allclose(h.t, t_march, atol=3e-4)


def test_mesh_hits_match_a_plain_loop():
    rng = np.random.default_rng(0)
    tri = rng.uniform(-0.2, 0.2, (30, 3, 3)) + [0.5, 0.0, 0.0]
    o = rng.normal(0, 0.01, (200, 3))
    d = rng.normal([1.0, 0, 0], 0.3, (200, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t, normal = _triangles(o, d, tri)
    for i in range(0, 200, 7):
        best = np.inf
        for v0, v1, v2 in tri:
            # the plane hit, then barycentric coordinates, written out differently
            nrm = np.cross(v1 - v0, v2 - v0)
            den = d[i] @ nrm
            if abs(den) < 1e-15:
                continue
            tt = ((v0 - o[i]) @ nrm) / den
            p = o[i] + tt * d[i]
            m = np.c_[v1 - v0, v2 - v0]
            uv, *_ = np.linalg.lstsq(m, p - v0, rcond=None)
            if tt > 0 and uv.min() >= 0 and uv.sum() <= 1:
                best = min(best, tt)
        assert t[i] == pytest.approx(best)
    hit = np.isfinite(t)
    assert hit.sum() > 50
    assert np.all((normal[hit] * d[hit]).sum(axis=1) <= 0)  # facing the ray


def test_scene_culling_never_changes_a_mesh_hit():
    rng = np.random.default_rng(1)
    s = Scene(use_embree=False)  # the numpy path's culling (Embree: the test above)
    for k in range(3):
        s.meshes.append(
            (
                rng.uniform(-0.05, 0.05, (20, 3, 3)) + [0.4, 0.3 * (k - 1), 0.0],
                s.material_index("white"),
            )
        )
    n = 600
    d = rng.normal([1.0, 0, 0], 0.4, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.zeros((n, 3))
    a = s.cast(o, d, groups=[slice(0, 300), slice(300, 600)])
    ts = np.stack([_triangles(o, d, tri)[0] for tri, _ in s.meshes], 1)
    np.testing.assert_array_equal(a.t, ts.min(axis=1))
    assert np.isfinite(a.t).sum() > 30


def test_embree_and_numpy_find_the_same_mesh_hits():
    pytest.importorskip("trimesh")
    pytest.importorskip("embreex")
    rng = np.random.default_rng(2)
    tri = rng.uniform(-0.1, 0.1, (200, 3, 3)) + [0.5, 0.0, 0.0]
    n = 3000
    d = rng.normal([1.0, 0, 0], 0.3, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = np.zeros((n, 3))
    out = []
    for use in (True, False):
        s = Scene(use_embree=use)
        s.meshes.append((tri, s.material_index("white")))
        out.append(s.cast(o, d, groups=[slice(0, n)]))
    a, b = out
    assert np.isfinite(a.t).sum() > 500
    both = np.isfinite(a.t) & np.isfinite(b.t)
    # Embree works in float32: a ray grazing a triangle's edge may go either way
    assert (np.isfinite(a.t) != np.isfinite(b.t)).mean() < 0.002
    np.testing.assert_allclose(a.t[both], b.t[both], atol=1e-6)
    np.testing.assert_allclose(a.normal[both], b.normal[both], atol=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_culling_a_group_whose_origins_spread_changes_no_hit(seed):
    """A sensor's path during a frame: one group, origins a few cm apart (issue 20)."""
    from sim.world import load_world

    scene = load_world("configs/worlds/table.yaml").scene()
    rng = np.random.default_rng(seed)
    n = 3000
    o = np.array([-0.3, 0.1, 0.1]) + rng.uniform(-0.04, 0.04, (n, 3)) * [1, 1, 0.1]
    d = rng.normal([1.0, 0, -0.3], 0.5, (n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    grouped = scene.cast(o, d, groups=[slice(0, n // 2), slice(n // 2, n)])
    plain = scene.cast(o, d)
    np.testing.assert_array_equal(grouped.t, plain.t)
    np.testing.assert_array_equal(grouped.material, plain.material)
    assert np.isfinite(plain.t).sum() > n // 2
