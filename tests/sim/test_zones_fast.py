"""The simulator's fast paths against the plain computations they replace, bit for bit.

Each fast path (a bucketed quantile lookup for all zones at once instead of one
``np.interp`` per zone; the diffuse table read by index instead of ``np.interp``; the
boxes' cached trigonometry; ``nan_to_num`` without its overhead) must give the same
float64 bits as the plain one, on random points and on the edge cases (table points
themselves, 0 and 1, nan, infinities), over several seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from sim import zones
from sim.geometry import _EPS, _box_table, _boxes, _cylinders, _nan_to_num, _nearest
from sim.materials import _DIFFUSE_GRID, MATERIALS, _diffuse_table
from sim.optics import default_optics


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and bool((a.view(np.int64) == b.view(np.int64)).all())


def _soft_setup(edge_deg):
    sigma = np.radians(np.asarray(edge_deg, dtype=np.float64))
    soft = np.flatnonzero(sigma > 0)
    plan = zones._plan(16, tuple(np.asarray(edge_deg, dtype=np.float64).tolist()))
    nominal = zones._NOMINAL_RAD
    return sigma, soft, plan, nominal


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("edge", ["fitted", "wide"])
def test_the_bucketed_quantiles_equal_np_interp_zone_by_zone(seed, edge):
    edge_deg = default_optics().edge_deg if edge == "fitted" else np.full(9, 6.0)
    sigma, soft, plan, nominal = _soft_setup(edge_deg)
    rng = np.random.default_rng(seed)
    for (a, b), quantile in (((0, 1), plan.az_quantile), ((2, 3), plan.el_quantile)):
        tables = zones._quantile_tables(
            tuple(nominal[soft, a].tolist()),
            tuple(nominal[soft, b].tolist()),
            tuple(sigma[soft].tolist()),
        )
        # random points, every table point of every zone, and the ends
        points = np.concatenate([c for _, c in tables])
        ends = [0.0, 1.0, np.nextafter(1.0, 0.0), 2.0**-14, 0.5, np.nextafter(2.0**-14, 0.0)]
        u = np.concatenate(
            [
                rng.random((soft.size, 20_000)),
                np.broadcast_to(points, (soft.size, points.size)),
                np.broadcast_to(np.array(ends), (soft.size, len(ends))),
                # points just beside table points (the tails' crowded buckets)
                np.broadcast_to(np.nextafter(points, 2.0), (soft.size, points.size)),
                np.broadcast_to(np.nextafter(points, -1.0), (soft.size, points.size)).clip(0),
            ],
            axis=1,
        )
        reference = zones._soft_quantile(u, nominal[soft, a], nominal[soft, b], sigma[soft])
        assert same_bits(quantile(u), reference)


def test_stratified_directions_keep_the_plain_stream_and_values():
    """The directions from the cached plan: the same two draws of the generator and the
    same numbers as computed plainly (the pre-plan formula, written out here)."""
    edge_deg = default_optics().edge_deg
    for seed in (0, 1, 2):
        rng_a, rng_b = np.random.default_rng(seed), np.random.default_rng(seed)
        dirs, omega = zones.stratified_directions(256, rng_a, edge_deg)
        g, nominal = 16, zones._NOMINAL_RAD
        cell = np.arange(g * g)
        ju, jv = rng_b.random((2, 9, g * g))
        u, v = (cell % g + ju) / g, (cell // g + jv) / g
        daz = (nominal[:, 1] - nominal[:, 0])[:, None]
        delv = (nominal[:, 3] - nominal[:, 2])[:, None]
        sigma = np.radians(edge_deg)
        az, el = nominal[:, 0:1] + u * daz, nominal[:, 2:3] + v * delv
        s = np.flatnonzero(sigma > 0)
        az[s] = zones._soft_quantile(u[s], nominal[s, 0], nominal[s, 1], sigma[s])
        el[s] = zones._soft_quantile(v[s], nominal[s, 2], nominal[s, 3], sigma[s])
        ce = np.cos(el)
        plain = np.stack([ce * np.cos(az), ce * np.sin(az), np.sin(el)], -1)
        assert same_bits(dirs, plain)
        assert same_bits(omega, ce * daz * delv / (g * g))
        assert rng_a.bit_generator.state == rng_b.bit_generator.state
    with pytest.raises(ValueError, match="square number"):
        zones.stratified_directions(250)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_diffuse_table_read_by_index_equals_np_interp(seed):
    rng = np.random.default_rng(seed)
    c = np.concatenate(
        [
            rng.random(50_000),
            rng.uniform(-0.5, 1.5, 1000),  # clipped to [0, 1] first
            _DIFFUSE_GRID,
            np.nextafter(_DIFFUSE_GRID, 2.0),
            [0.0, -0.0, 1.0, np.nextafter(1.0, 0.0), np.inf, -np.inf, np.nan],
        ]
    )
    tested = 0
    for m in MATERIALS.values():
        if m.lambertian:
            continue
        table = _diffuse_table(m.roughness_rad, m.refractive_index)
        reference = np.interp(np.clip(c, 0.0, 1.0), _DIFFUSE_GRID, table)
        assert same_bits(m.diffuse(c), reference), m.name
        tested += 1
    assert tested >= 3


def test_nan_to_num_equals_numpys():
    x = np.array([np.nan, -np.nan, np.inf, -np.inf, 0.0, -0.0, 1.5, -1e308, 5e-324])
    assert same_bits(_nan_to_num(x), np.nan_to_num(x))


# the ray-box and ray-cylinder tests as they were before the speed-up (commit 2875316)


def _boxes_plain(o, d, b):
    cx, cy, yaw, hx, hy, z0, z1, mat = (b[:, i] for i in range(8))
    c, s = np.cos(yaw), np.sin(yaw)
    # the ray in each box's frame, (n, p); normals are built for the nearest hit only
    ox, oy = o[:, 0:1] - cx, o[:, 1:2] - cy
    lo = (c * ox + s * oy, -s * ox + c * oy, o[:, 2:3] - 0.5 * (z0 + z1))
    ld = (
        c * d[:, 0:1] + s * d[:, 1:2],
        -s * d[:, 0:1] + c * d[:, 1:2],
        np.broadcast_to(d[:, 2:3], ox.shape),
    )
    half = (hx, hy, 0.5 * (z1 - z0))
    t_near = np.full(ox.shape, -np.inf)
    t_far = np.full(ox.shape, np.inf)
    axis = np.zeros(ox.shape, dtype=np.int8)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(3):
            # A ray parallel to a slab gets t = -inf/+inf (inside it) or +-inf of one sign
            # (outside: no overlap), from IEEE arithmetic; only a ray exactly on a face
            # plane gives nan, which counts as a miss.
            inv = 1.0 / ld[k]
            t1, t2 = (-half[k] - lo[k]) * inv, (half[k] - lo[k]) * inv
            ta, tb = np.minimum(t1, t2), np.maximum(t1, t2)
            axis = np.where(ta > t_near, k, axis)
            t_near = np.maximum(t_near, ta)
            t_far = np.minimum(t_far, tb)
    t = np.where((t_near <= t_far) & (t_near > _EPS), t_near, np.inf)
    r, j, tb = _nearest(t)
    ax = axis[r, j]
    ld_hit = np.stack([ld[0][r, j], ld[1][r, j], ld[2][r, j]], 1)
    nl = np.zeros((r.size, 3))
    nl[r, ax] = -np.sign(ld_hit[r, ax])
    cj, sj = c[j], s[j]
    normal = np.stack([cj * nl[:, 0] - sj * nl[:, 1], sj * nl[:, 0] + cj * nl[:, 1], nl[:, 2]], 1)
    return tb, normal, np.where(np.isfinite(tb), mat[j].astype(np.int64), -1)


def _cylinders_plain(o, d, cyl):
    cx, cy, rad, z0, z1, mat = (cyl[:, i] for i in range(6))
    ox, oy = o[:, 0:1] - cx, o[:, 1:2] - cy
    dx, dy, dz = d[:, 0:1], d[:, 1:2], d[:, 2:3]
    a = dx * dx + dy * dy
    bq = ox * dx + oy * dy
    cq = ox * ox + oy * oy - rad * rad
    disc = bq * bq - a * cq
    with np.errstate(divide="ignore", invalid="ignore"):
        t_side = (-bq - np.sqrt(np.maximum(disc, 0))) / a
        z_side = o[:, 2:3] + t_side * dz
        t_side = np.where(
            (disc >= 0) & (a > _EPS) & (t_side > _EPS) & (z_side >= z0) & (z_side <= z1),
            t_side,
            np.inf,
        )
        # the cap a ray can enter: the top going down, the bottom going up
        zc = np.where(dz < 0, z1, z0)
        t_cap = (zc - o[:, 2:3]) / dz
        px, py = ox + t_cap * dx, oy + t_cap * dy
        t_cap = np.where((t_cap > _EPS) & (px * px + py * py <= rad * rad), t_cap, np.inf)
    cap = t_cap < t_side
    t = np.where(cap, t_cap, t_side)
    r, j, tb = _nearest(t)
    on_cap = cap[r, j]
    with np.errstate(invalid="ignore"):
        hx = ox[r, j] + tb * dx[:, 0]
        hy = oy[r, j] + tb * dy[:, 0]
        side_n = np.stack([hx / rad[j], hy / rad[j], np.zeros(r.size)], 1)
    cap_n = np.zeros((r.size, 3))
    cap_n[:, 2] = -np.sign(dz[:, 0])
    normal = np.where(on_cap[:, None], cap_n, np.nan_to_num(side_n))
    return tb, normal, np.where(np.isfinite(tb), mat[j].astype(np.int64), -1)


def _rays(rng, n=3000):
    o = np.c_[rng.uniform(-2, 2, (n, 2)), rng.uniform(0.0, 0.6, n)]
    d = rng.normal(size=(n, 3))
    d[: n // 4, 2] = 0.0  # horizontal rays: parallel to the z slabs and the caps
    d[n // 4 : n // 3, :2] = 0.0  # vertical rays: parallel to the sides
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return o, d


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_boxes_equal_the_plain_slab_test(seed):
    """Boxes with their cached columns (cos, sin, centre, negated halves), from the scene's
    table or the plain 8 columns, give the hits of the plain slab test."""
    rng = np.random.default_rng(seed)
    p = 5
    boxes = np.c_[
        rng.uniform(-1, 1, (p, 2)),
        rng.uniform(-np.pi, np.pi, p),
        rng.uniform(0.02, 0.3, (p, 2)),
        np.zeros(p),
        rng.uniform(0.02, 0.5, p),
        np.arange(p),
    ]
    o, d = _rays(rng)
    plain = _boxes_plain(o, d, boxes)
    assert np.isfinite(plain[0]).sum() > len(o) // 20  # some rays hit
    for fast in (_boxes(o, d, boxes), _boxes(o, d, _box_table(boxes))):
        for a, b in zip(plain, fast, strict=True):
            assert same_bits(a, b)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cylinders_equal_the_plain_test(seed):
    rng = np.random.default_rng(seed)
    p = 4
    cyl = np.c_[
        rng.uniform(-1, 1, (p, 2)),
        rng.uniform(0.02, 0.3, p),
        np.zeros(p),
        rng.uniform(0.05, 0.5, p),
        np.arange(p),
    ]
    o, d = _rays(rng)
    plain, fast = _cylinders_plain(o, d, cyl), _cylinders(o, d, cyl)
    assert np.isfinite(plain[0]).sum() > 50  # some rays hit
    for a, b in zip(plain, fast, strict=True):
        assert same_bits(a, b)
