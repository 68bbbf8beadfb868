"""Is a deviation a new floor? The floor's geometry per zone, and a frame checked against it.

Pure numpy; no I/O. A change of floor material at the same height changes how much light
each part of a zone's footprint returns (albedo, reflectance against incidence), not
*where* the footprint is: the return starts at the same range (the zone's nearest floor
ray), ends at the same range (its farthest), and nothing returns from nearer. An object
or a wall returns from nearer than the floor (space carving: light from a range means
something is there); a cliff or a divot removes the far part of the return or moves it
later; a step up or down moves the start. So, per zone, from the calibration frames:

- ``lead``: where the ambient-removed return first rises to 5 % of its peak (sub-bin);
- ``trail``: the last bin with a return (``SNR`` Poisson sigmas above ambient);
- ``early``: the share of the return before the floor's earliest ``lead`` (minus a margin);
- ``total``: the return's size (albedo), to tell a dark floor from no floor at all.

A frame is *plane-like* when in every zone its lead and trail are where the floor's are
(within ``max(3 sd, tolerance)``), its early share is no larger, and its return is not
missing; the reasons it is not are named per zone. Bins are taken from 6 cm (past the
package's own crosstalk) to a little beyond the detection window.

A material changes how far out a zone's return stays above the noise: a glossy floor (the
paper's tile) returns little at grazing incidence, so its far zones' returns end several
bins nearer than a matte floor's, where a table edge would also end them. ``check(h,
within_window=True)``, the test of a floor to learn, therefore asks only that a return
reach the end of the detection window (``window_last``, within the tolerance); the
strict test (the default) also asks that it reach as far beyond it as the floor's did, for
the calibration's guard and validation (``hazards``) and the cruise-speed refit, where a
frame of an edge just past the window must not count as the floor.

This is necessary for a new floor, not sufficient: an object that sits inside the floor's
footprint and returns no earlier than the floor is the paper's geometry-albedo ambiguity,
which one frame cannot resolve. The robot therefore only learns while every frame of a
slow drive onto the new floor stays plane-like (``robot_app.core``), and fits, then
validates, before it trusts the result.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from robot_app.detection import ambient_level

FIRST_BIN = 17  # ~6 cm: the package's crosstalk peaks at bins 13-15
BEYOND_WINDOW = 8  # bins past the detection window that still count (~11 cm)
LEAD_TOL_BINS = 1.0  # a 1 cm step seen at 34 deg moves the near edge by ~1.3 bins
TRAIL_TOL_BINS = 5.0  # the far edge depends on reflectance at grazing incidence, too (~7 cm)
EARLY_TOL = 0.05  # share of the return allowed before the floor's nearest range
MISSING_FRACTION = 0.03  # a return under 3 % of the floor's smallest is missing
SNR = 5.0  # Poisson sigmas above ambient for a bin to count as a return
EDGE_FRACTION = 0.05  # the return's edges: where it rises above, and last is at, 5 % of its
# peak (a share of the peak, so a brighter or darker floor does not move them)
FARTHER = "farther"  # a reason's word for a return later than the floor's (``hazards``)
ENDS = "ends"  # a reason's word for a return that ends elsewhere (nearer or farther)


def _zone_features(h: np.ndarray, stops: np.ndarray, early_before: np.ndarray | None):
    """``h (n, zones, bins)`` counts -> lead, trail (last bin with a return), trail5 (last at
    5 % of the peak), total (n, zones) and early share."""
    h = np.asarray(h, dtype=np.float64)
    n, z, b = h.shape
    a = ambient_level(h.reshape(n * z, b)).reshape(n, z, 1)
    r = h - a
    bins = np.arange(b)
    inside = (bins[None, None, :] >= FIRST_BIN) & (bins[None, None, :] < stops[None, :, None])
    sig = (r > SNR * np.sqrt(np.maximum(a, 1.0))) & inside
    rr = np.where(sig, r, 0.0)
    total = rr.sum(axis=2)
    peak = rr.max(axis=2)
    has = total > 0
    level = EDGE_FRACTION * peak[..., None]
    above = rr >= level
    first = np.argmax(above, axis=2)
    # sub-bin: where the rising edge crosses the level, between the bin before and it
    flat = rr.reshape(-1)
    at = first.ravel() + b * np.arange(n * z)
    prev = flat[at - (first.ravel() > 0)].reshape(n, z)
    cur = flat[at].reshape(n, z)
    frac = np.minimum(np.maximum((level[..., 0] - prev) / np.maximum(cur - prev, 1e-9), 0.0), 1.0)
    lead = np.where(has, first - 1 + frac, np.nan)
    last = b - 1 - np.argmax(sig[..., ::-1], axis=2)  # the last bin with any return
    trail = np.where(has, last, np.nan).astype(np.float64)
    last5 = b - 1 - np.argmax(above[..., ::-1], axis=2)  # the last at 5 % of the peak
    trail5 = np.where(has, last5, np.nan).astype(np.float64)
    early = np.zeros((n, z))
    if early_before is not None:
        before = bins[None, None, :] < early_before[None, :, None]
        early = np.where(has, (rr * before).sum(axis=2) / np.maximum(total, 1e-9), 0.0)
    return lead, trail, trail5, total, early


@dataclass(frozen=True)
class FloorGeometry:
    """One sensor's floor, per zone (arrays ``(zones,)``), from its calibration frames."""

    stops: np.ndarray  # last bin (exclusive) looked at
    window_last: np.ndarray  # the detection window's last bin
    has_return: np.ndarray  # bool: the floor returns light inside the bins looked at
    lead_mean: np.ndarray
    lead_sd: np.ndarray
    trail_mean: np.ndarray
    trail_sd: np.ndarray
    trail5_mean: np.ndarray
    trail5_sd: np.ndarray
    early_before: np.ndarray  # bins before this are nearer than the floor
    early_max: np.ndarray
    total_min: np.ndarray
    total_max: np.ndarray

    @classmethod
    def fit(cls, h: np.ndarray, window_stops) -> FloorGeometry:
        """``h (n, zones, bins)``: clear-floor frames; ``window_stops``: each zone's
        detection window end (exclusive bin), one or per zone."""
        h = np.asarray(h)
        z, b = h.shape[1], h.shape[2]
        ends = np.broadcast_to(np.asarray(window_stops), (z,))
        stops = np.clip(ends + BEYOND_WINDOW, 0, b)
        lead, trail, trail5, total, _ = _zone_features(h, stops, None)
        has = np.mean(np.isfinite(lead), axis=0) >= 0.9
        lead_c = np.where(np.isfinite(lead), lead, np.nan)
        trail_c = np.where(np.isfinite(trail), trail, np.nan)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            # a zone with no return in any frame (a dead sensor, a zone past an edge): its
            # statistics are NaN, and ``has_return`` is False for it
            warnings.simplefilter("ignore", RuntimeWarning)
            lm, ls = np.nanmean(lead_c, axis=0), np.nanstd(lead_c, axis=0)
            tm, ts = np.nanmean(trail_c, axis=0), np.nanstd(trail_c, axis=0)
            t5m, t5s = np.nanmean(trail5, axis=0), np.nanstd(trail5, axis=0)
            lmin = np.nanmin(np.where(np.isfinite(lead_c), lead_c, np.inf), axis=0)
            total_min = (
                np.where(has, np.nanmin(np.where(total > 0, total, np.nan), axis=0), 0.0)
                if np.any(total > 0)
                else np.zeros(z)
            )
        early_before = np.where(has, np.floor(lmin) - 2.0, stops.astype(np.float64))
        early = _zone_features(h, stops, early_before)[4]
        return cls(
            stops=stops.astype(np.int64),
            window_last=np.clip(ends - 1, 0, b - 1).astype(np.float64),
            has_return=has,
            lead_mean=np.nan_to_num(lm),
            lead_sd=np.nan_to_num(ls),
            trail_mean=np.nan_to_num(tm),
            trail_sd=np.nan_to_num(ts),
            trail5_mean=np.nan_to_num(t5m),
            trail5_sd=np.nan_to_num(t5s),
            early_before=early_before,
            early_max=early.max(axis=0),
            total_min=total_min,
            total_max=total.max(axis=0),
        )

    def check(self, h: np.ndarray, *, within_window: bool = False) -> list[str]:
        """``h (zones, bins)`` one frame -> why it is not a plane where the floor is, per
        zone (empty: plane-like). ``within_window``: a return need only reach the end of
        the detection window, not as far past it as the floor's (a new floor's test)."""
        return self._reasons(self._features(h), self._ends(within_window))

    def checks(self, h: np.ndarray) -> tuple[list[str], list[str]]:
        """``check(h)`` and ``check(h, within_window=True)``, the frame's features found
        once."""
        feats = self._features(h)
        strict = self._reasons(feats, self._ends(False))
        if not np.any(self.window_last < self.trail_mean):
            return strict, strict
        return strict, self._reasons(feats, self._ends(True))

    def _features(self, h: np.ndarray) -> tuple[np.ndarray, ...]:
        """One frame's zone features (``_zone_features``): lead, trail, trail5, total,
        early."""
        h = np.asarray(h)[None]
        return tuple(v[0] for v in _zone_features(h, self.stops, self.early_before))

    def _reasons(self, feats, ends: np.ndarray) -> list[str]:
        """The reasons of ``check`` from a frame's zone features."""
        lead, trail, trail5, total, early = feats
        why = []
        for z in self._odd_zones(lead, trail, trail5, total, early, ends):
            if self.has_return[z]:
                if total[z] < MISSING_FRACTION * self.total_min[z] or not np.isfinite(lead[z]):
                    why.append(f"zone {z}: return missing")
                    continue
                if abs(lead[z] - self.lead_mean[z]) > max(3 * self.lead_sd[z], LEAD_TOL_BINS):
                    side = "nearer" if lead[z] < self.lead_mean[z] else FARTHER
                    why.append(
                        f"zone {z}: return starts {side} (bin {lead[z]:.0f}, floor "
                        f"{self.lead_mean[z]:.1f})"
                    )
                    continue
                # nearer: the last bin with any return (a cliff cuts it); a darker floor's
                # far return sinks into the noise sooner, so only when no weaker
                tol = max(3 * self.trail_sd[z], TRAIL_TOL_BINS)
                if total[z] >= self.total_min[z] and trail[z] < ends[z] - tol:
                    what = "window ends at" if ends[z] < self.trail_mean[z] else "floor"
                    why.append(
                        f"zone {z}: return {ENDS} nearer (bin {trail[z]:.0f}, {what} "
                        f"{ends[z]:.1f})"
                    )
                    continue
                # farther: where it falls to 5 % of its peak (a divot's lower floor is
                # strong; a weak far tail of a brighter material is not)
                tol5 = max(3 * self.trail5_sd[z], TRAIL_TOL_BINS)
                if trail5[z] > self.trail5_mean[z] + tol5:
                    why.append(
                        f"zone {z}: return {ENDS} {FARTHER} (bin {trail5[z]:.0f}, floor "
                        f"{self.trail5_mean[z]:.1f})"
                    )
                    continue
                if early[z] > self.early_max[z] + EARLY_TOL:
                    why.append(f"zone {z}: {early[z]:.0%} of the return nearer than the floor")
            elif total[z] > max(3.0 * self.total_max[z], 0.0) and np.isfinite(lead[z]):
                why.append(f"zone {z}: a return where the floor gives none")
        return why

    def _ends(self, within_window: bool) -> np.ndarray:
        """Where a zone's return must reach: the floor's, or no farther than the window."""
        if within_window:
            return np.minimum(self.trail_mean, self.window_last)
        return self.trail_mean

    def hazards(self, histograms: np.ndarray) -> list[str]:
        """``check``'s reasons that something is near: an earlier return, one that ends
        nearer, or one missing. A return that starts or ends farther is left out: a floor
        that changes far ahead, or a divot at the far end of the view, which frames
        nearer to it show as more than that before the robot gets there."""
        return [w for w in self.check(histograms) if f" {FARTHER} " not in w]

    @staticmethod
    def ends_only(reasons: list[str]) -> bool:
        """Whether ``check``'s reasons all say only that a return ends elsewhere (nearer or
        farther), which a textured floor's frame does now and then; not an earlier
        return, nor a missing one."""
        return all(f" {ENDS} " in r for r in reasons)

    def _odd_zones(self, lead, trail, trail5, total, early, ends) -> np.ndarray:
        """The zones ``check`` has something to say about (all its tests at once, so a
        plane-like frame costs no loop over the zones)."""
        with np.errstate(invalid="ignore"):
            floor = (
                (total < MISSING_FRACTION * self.total_min)
                | ~np.isfinite(lead)
                | (np.abs(lead - self.lead_mean) > np.maximum(3 * self.lead_sd, LEAD_TOL_BINS))
                | (
                    (total >= self.total_min)
                    & (trail < ends - np.maximum(3 * self.trail_sd, TRAIL_TOL_BINS))
                )
                | (trail5 > self.trail5_mean + np.maximum(3 * self.trail5_sd, TRAIL_TOL_BINS))
                | (early > self.early_max + EARLY_TOL)
            )
            none = (total > np.maximum(3.0 * self.total_max, 0.0)) & np.isfinite(lead)
        return np.flatnonzero(np.where(self.has_return, floor, none))
