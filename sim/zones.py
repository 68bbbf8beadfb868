"""The TMF8820's zones in 3x3 mode as the emulator casts them: ray directions, weights.

Which zone looks where comes from THE zone table, ``drivers.tmf8820.zones`` (roll 0: the
package horizontal, ``2 1 0 / 5 4 3 / 8 7 6`` looking out); a mount's roll is part of the
sensor's ``Pose`` (``rotation_ypr(..., roll)``: right-handed about the optical axis, the
same convention as the table's ``roll_deg``). Sensor frame: x forward, y left, z up;
azimuth positive to the left, elevation positive up.

A zone's sensitivity over direction is its nominal extent with soft edges: the product
of two normal-CDF steps (azimuth, elevation) of width ``edge_deg`` (a box blurred by a
normal of that width). Rays are stratified in proportion to it (inverse-CDF sampling in
each angle over the extent widened by ``3 * edge_deg``), so every ray of a zone carries
the same weight and soft edges cost no extra ray noise. The fitted constants live in
``sim.optics`` (a frozen value from a data file), not here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.special import ndtr

from drivers.tmf8820.zones import H_EDGES_DEG, V_EDGES_DEG, zone_extent_deg

TOP_EDGE_DEG = float(V_EDGES_DEG[-1])
LEFT_EDGE_DEG = float(H_EDGES_DEG[-1])
N_ZONES = 9
N_BINS = 128
EMITTER_FWHM_DEG = 63.0
EDGE_MARGIN = 3.0  # rays reach this many edge widths beyond a zone's nominal extent


def stratified_directions(
    rays_per_zone: int,
    rng: np.random.Generator | None = None,
    edge_deg: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Unit ray directions in the sensor frame, ``(9, rays, 3)``, and each ray's weight
    ``(9, rays)``: its share of the zone's sensitivity-weighted solid angle.

    Rays are stratified on a ``g x g`` grid in the zone's (azimuth, elevation)
    sensitivity, jittered within their cells when ``rng`` is given (else cell centres).
    ``edge_deg``: one width or one per zone. A zone with ``edge_deg = 0`` gets a uniform
    grid over its nominal extent and the weights are the plain solid angles.
    """
    g = round(math.sqrt(rays_per_zone))
    if g * g != rays_per_zone:
        raise ValueError(f"rays_per_zone must be a square number, got {rays_per_zone}")
    if isinstance(edge_deg, np.ndarray) and edge_deg.shape == (N_ZONES,):
        edge = edge_deg.astype(np.float64, copy=False)
    else:
        edge = np.broadcast_to(np.asarray(edge_deg, dtype=np.float64), (N_ZONES,))
    plan = _plan(g, tuple(edge.tolist()))
    if rng is not None:
        ju, jv = rng.random((2, N_ZONES, g * g))
    else:
        ju = jv = np.full((N_ZONES, g * g), 0.5)
    u, v = (plan.col + ju) / g, (plan.row + jv) / g  # (9, g*g) in [0, 1)
    az = plan.az_lo + u * plan.daz
    el = plan.el_lo + v * plan.delv
    if plan.soft.size:
        az[plan.soft] = plan.az_quantile(u[plan.soft])
        el[plan.soft] = plan.el_quantile(v[plan.soft])
    ce = np.cos(el)
    dirs = np.empty((N_ZONES, g * g, 3))
    np.multiply(ce, np.cos(az), out=dirs[..., 0])
    np.multiply(ce, np.sin(az), out=dirs[..., 1])
    np.sin(el, out=dirs[..., 2])
    # the soft profile integrates to the nominal width, so the weights keep their sum
    return dirs, ce * plan.daz * plan.delv / (g * g)


@dataclass(frozen=True)
class Cells:
    """Jittered rays and the cells of the zone they stand for (``stratified_cells``).

    ``dirs (9, r, 3)`` and ``weights (9, r)`` as ``stratified_directions``; per ray, its
    cell's sensitivity-weighted mean direction ``centre (9, r, 3)``, and ``across_u``,
    ``across_v (9, r, 3)``: the change of direction across the cell along the grid's two
    axes (azimuth, elevation), over the width of a uniform box with the variance of the
    cell's sensitivity in that angle. The cells' values do not depend on the jitter."""

    dirs: np.ndarray
    weights: np.ndarray
    centre: np.ndarray | None
    across_u: np.ndarray | None
    across_v: np.ndarray | None

    FIELDS = ("dirs", "weights", "centre", "across_u", "across_v")


def stratified_cells(
    rays_per_zone: int, rng: np.random.Generator, edge_deg: float | np.ndarray = 0.0
) -> Cells:
    """``stratified_directions`` with what the emulator needs to spread each ray's return
    over its cell (``sim.emulator``: the surface a ray hits is extended over the ray's
    cell, so the histogram sees the cell's spread of ranges, not one range)."""
    g = round(math.sqrt(rays_per_zone))
    dirs, weights = stratified_directions(rays_per_zone, rng, edge_deg)
    edge = np.broadcast_to(np.asarray(edge_deg, dtype=np.float64), (N_ZONES,))
    centre, across_u, across_v = _cell_frame(g, tuple(edge.tolist()))
    return Cells(dirs, weights, centre, across_u, across_v)


@lru_cache(maxsize=16)
def _cell_frame(g: int, edge_deg: tuple[float, ...]) -> tuple[np.ndarray, ...]:
    """``Cells.centre``, ``across_u``, ``across_v`` of every cell ``(9, g*g, 3)``."""
    az, w_az, el, w_el = _cell_moments(g, edge_deg)
    ce, se, ca, sa = np.cos(el), np.sin(el), np.cos(az), np.sin(az)
    centre = np.stack([ce * ca, ce * sa, se], axis=-1)
    # d dir / d az = (-ce sa, ce ca, 0); d dir / d el = (-se ca, -se sa, ce)
    across_u = np.stack([-ce * sa, ce * ca, np.zeros_like(ce)], axis=-1) * w_az[..., None]
    across_v = np.stack([-se * ca, -se * sa, ce], axis=-1) * w_el[..., None]
    for a in (centre, across_u, across_v):
        a.setflags(write=False)
    return centre, across_u, across_v


@lru_cache(maxsize=16)
def _cell_moments(g: int, edge_deg: tuple[float, ...]) -> tuple[np.ndarray, ...]:
    """Per zone and cell ``(9, g*g)``: the mean azimuth and the width of the uniform box
    with the same variance (``sqrt(12)`` sd) of the sensitivity within the cell, then the
    same for elevation. A cell in the soft tail spans a wide angle with most of its
    weight at its inner end; its moments say where its light comes from and how spread."""
    plan = _plan(g, edge_deg)
    sub = 64
    u = (np.arange(g)[:, None] + (np.arange(sub)[None, :] + 0.5) / sub).ravel() / g  # (g*sub,)
    out = []
    for lo, width, quantile in (
        (plan.az_lo, plan.daz, plan.az_quantile),
        (plan.el_lo, plan.delv, plan.el_quantile),
    ):
        x = np.broadcast_to(lo + u[None, :] * width, (N_ZONES, u.size)).copy()
        if plan.soft.size:
            x[plan.soft] = quantile(np.broadcast_to(u, (plan.soft.size, u.size)).copy())
        x = x.reshape(N_ZONES, g, sub)
        mean, sd = x.mean(axis=2), x.std(axis=2)
        out.append((mean, np.maximum(np.sqrt(12.0) * sd, 1e-9)))
    (m_az, w_az), (m_el, w_el) = out
    col, row = plan.col.astype(np.int64), plan.row.astype(np.int64)
    return m_az[:, col], w_az[:, col], m_el[:, row], w_el[:, row]


_QUANTILE_GRID = 512
# each zone's nominal (az_lo, az_hi, el_lo, el_hi) in radians, from the zone table
_NOMINAL_RAD = np.radians(np.array([zone_extent_deg(z) for z in range(N_ZONES)]))
_NOMINAL_RAD.setflags(write=False)


class _Quantiles:
    """The quantile functions of several zones' soft boxes (``_quantile_tables``),
    evaluated for all zones in one pass: the same numbers as ``np.interp(u[z], cdf_z,
    x_z)`` zone by zone, bit for bit (``tests/sim/test_zones_fast.py``), for ``u`` in
    ``[0, 1]``.

    ``np.interp`` binary-searches each point's interval. Here a point's bucket among
    ``BUCKETS`` equal steps of ``u`` gives the interval at the bucket's start; one
    comparison moves it past a table point inside the bucket, and only the few points
    in buckets with more table points than one (in the tails) walk on."""

    BUCKETS = 16384  # a power of two: u * BUCKETS and b / BUCKETS are exact

    def __init__(self, tables: list[tuple[np.ndarray, np.ndarray]]) -> None:
        k, m = len(tables), self.BUCKETS
        # each zone's table and one more point (its last again, above any u), so that
        # j + 1 is in the zone's row for every j; np.interp's slopes between the points
        x = np.array([np.r_[x, x[-1]] for x, _ in tables])
        cdf = np.array([np.r_[c, 2.0] for _, c in tables])
        slope = np.zeros_like(x)
        slope[:, :-1] = (x[:, 1:] - x[:, :-1]) / (cdf[:, 1:] - cdf[:, :-1])
        self.cdf, self._x, self._slope = cdf.ravel(), x.ravel(), slope.ravel()
        width = cdf.shape[1]
        # per bucket b (b / m to (b + 1) / m, one more for u = 1): the interval at its
        # start, the last point <= b / m (c * m <= b: ceil(c * m) <= b), and the last
        # point below its end (c * m < b + 1: floor(c * m) <= b); c * m is exact
        lo, multi = [], []
        for _, c in tables:
            cm = c * m
            start = np.cumsum(np.bincount(np.ceil(cm).astype(np.int64), minlength=m + 1)) - 1
            end = np.cumsum(np.bincount(np.floor(cm).astype(np.int64), minlength=m + 1)) - 1
            lo.append(start[: m + 1])
            multi.append(end[: m + 1] - start[: m + 1] > 1)
        # per bucket: its start's interval in the zone's row, times 2, plus 1 where the
        # bucket holds more than one table point (int16: a small table stays in cache)
        code = 2 * np.array(lo) + np.array(multi)
        self._code = code.astype(np.int16).ravel()
        self._row0 = (width * np.arange(k))[:, None]
        self._bucket0 = ((m + 1) * np.arange(k))[:, None]

    def __call__(self, u: np.ndarray) -> np.ndarray:
        cdf = self.cdf
        b = (u * self.BUCKETS).astype(np.int64)  # floor, for u >= 0
        b += self._bucket0
        code = self._code[b]
        j = (code >> 1) + self._row0
        j += cdf[j + 1] <= u
        multi = (code & 1).astype(bool)
        if multi.any():  # walk on to the interval with cdf[j] <= u < cdf[j + 1]
            rows, cols = np.nonzero(multi)
            jj, uu = j[rows, cols], u[rows, cols]
            while (step := cdf[jj + 1] <= uu).any():
                jj += step
            j[rows, cols] = jj
        c0, x0 = cdf[j], self._x[j]
        # np.interp's arithmetic: slope * (u - xp[j]) + fp[j], and fp[j] where u == xp[j]
        # (which gives the last value at u = 1)
        return np.where(u == c0, x0, self._slope[j] * (u - c0) + x0)


@dataclass(frozen=True)
class _Plan:
    """What ``stratified_directions`` needs that does not change between frames."""

    col: np.ndarray  # (1, g*g) float: each cell's column, row
    row: np.ndarray
    az_lo: np.ndarray  # (9, 1)
    el_lo: np.ndarray
    daz: np.ndarray  # (9, 1): the nominal widths
    delv: np.ndarray
    soft: np.ndarray  # the zones with soft edges
    az_quantile: _Quantiles | None
    el_quantile: _Quantiles | None


@lru_cache(maxsize=16)
def _plan(g: int, edge_deg: tuple[float, ...]) -> _Plan:
    nominal = _NOMINAL_RAD  # (9, 4)
    cell = np.arange(g * g)
    sigma = np.radians(np.array(edge_deg))
    soft = np.flatnonzero(sigma > 0)
    quantiles = [None, None]
    if soft.size:
        for k, (a, b) in enumerate(((0, 1), (2, 3))):
            quantiles[k] = _Quantiles(
                _quantile_tables(
                    tuple(nominal[soft, a].tolist()),
                    tuple(nominal[soft, b].tolist()),
                    tuple(sigma[soft].tolist()),
                )
            )
    return _Plan(
        col=(cell % g).astype(np.float64),
        row=(cell // g).astype(np.float64),
        az_lo=nominal[:, 0:1].copy(),
        el_lo=nominal[:, 2:3].copy(),
        daz=(nominal[:, 1] - nominal[:, 0])[:, None],
        delv=(nominal[:, 3] - nominal[:, 2])[:, None],
        soft=soft,
        az_quantile=quantiles[0],
        el_quantile=quantiles[1],
    )


def _soft_quantile(u: np.ndarray, lo: np.ndarray, hi: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Angles ``(z, k)`` at quantiles ``u`` of the soft box ``Phi((x - lo) / s) - Phi((x -
    hi) / s)`` of each zone (``lo``, ``hi``, ``sigma``: ``(z,)``): the plain reference of
    ``_Quantiles``, one ``np.interp`` per zone."""
    tables = _quantile_tables(tuple(lo.tolist()), tuple(hi.tolist()), tuple(sigma.tolist()))
    out = np.empty_like(u)
    for z, (x, cdf) in enumerate(tables):
        out[z] = np.interp(u[z], cdf, x)
    return out


@lru_cache(maxsize=64)
def _quantile_tables(lo: tuple, hi: tuple, sigma: tuple) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per zone, the angle grid and the normalised CDF of its soft box (cached: the same
    few zone profiles are sampled every frame)."""
    out = []
    for a, b, s in zip(lo, hi, sigma, strict=True):
        x = np.linspace(a - EDGE_MARGIN * s, b + EDGE_MARGIN * s, _QUANTILE_GRID)
        pdf = ndtr((x - a) / s) - ndtr((x - b) / s)
        cdf = np.concatenate([[0.0], np.cumsum(0.5 * (pdf[1:] + pdf[:-1]) * np.diff(x))])
        out.append((x, cdf / cdf[-1]))
    return out


def pulse_matrix(pulse: np.ndarray, pulse_peak: int, pulse_steps: int) -> np.ndarray:
    """``(N_BINS * pulse_steps, N_BINS)``: a unit return at position ``q / pulse_steps``
    (in bins, the spline-peak convention of ``zero_bin``) becomes row ``q``, the binned
    pulse."""
    s = pulse_steps
    q = np.arange(N_BINS * s)[:, None]
    j = np.arange(N_BINS)[None, :] * s - q + pulse_peak * s  # table index of bin i
    ok = (j >= 0) & (j < len(pulse))
    return np.where(ok, pulse[np.clip(j, 0, len(pulse) - 1)], 0.0)
