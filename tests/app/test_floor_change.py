"""``FloorGeometry.check`` reports per zone; only the zones with something to report are
looked at one by one, which must leave the reasons exactly as a loop over every zone."""

from __future__ import annotations

import numpy as np
import pytest

from robot_app.floor_change import FloorGeometry
from tests.conftest import synthetic_frames

DARK = 8  # a zone where the floor returns nothing
PEAK = 40  # the floor's return, bins


def _ambient(rng, *shape):
    return rng.poisson(150.0, (*shape, 128)).astype(np.float64)


def _floor(rng):
    h = synthetic_frames(40, rng, peak_bin=PEAK).astype(np.float64)
    h[:, DARK] = _ambient(rng, 40)
    h[::4, DARK, 40:43] += 400.0  # a weak return in a quarter of the frames: not the floor's
    return FloorGeometry.fit(h, 73)


def _frames(rng, n, **kw):
    h = synthetic_frames(n, rng, **{"peak_bin": PEAK, **kw}).astype(np.float64)
    h[:, DARK] = _ambient(rng, n)
    return h


def _odd_frames(rng):
    """Plane-like frames, and frames each zone of which may fail a different test."""
    frames = [
        _frames(rng, 3),  # the floor itself
        _frames(rng, 2, peak_bin=PEAK + 6),  # farther
        _frames(rng, 2, peak_bin=PEAK - 6),  # nearer
        _frames(rng, 2, bump_zone=2, bump_bin=25, bump_counts=2e5),  # an object in front
    ]
    odd = _frames(rng, 6)
    odd[0, 5] = _ambient(rng)  # no return: missing
    odd[1, 1] *= 2.0  # brighter (not missing) ...
    odd[1, 1, PEAK + 4 :] = _ambient(rng)[: 124 - PEAK]  # ... its far part cut off
    odd[2, 3, 60:70] += 2e4  # a strong later return: ends farther
    odd[3, 6, 17:33] += 0.03 * odd[3, 6].max()  # a weak nearer return, the start unmoved
    odd[4, DARK] = odd[4, 0]  # a return where the floor gives none
    odd[5] = _ambient(rng, 9)  # nothing at all in any zone
    several = odd[0].copy()  # several zones, each its own reason, in zone order
    several[[3, 6, DARK]] = odd[2, 3], odd[3, 6], odd[4, DARK]
    return list(np.concatenate([*frames, odd, several[None]]))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_check_gives_the_reasons_of_a_loop_over_every_zone(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    floor = _floor(rng)
    assert not floor.has_return[DARK] and floor.has_return[:DARK].all()
    frames = _odd_frames(rng)
    ours = [floor.checks(f) for f in frames]
    monkeypatch.setattr(FloorGeometry, "_odd_zones", lambda self, lead, *_: range(lead.size))
    every_zone = [floor.checks(f) for f in frames]
    assert ours == every_zone
    ours = [strict for strict, _ in ours]
    # the frames exercise every kind of reason, and plane-like frames give none
    said = " ".join(r for why in ours for r in why)
    for kind in (
        "missing",
        "starts nearer",
        "starts farther",
        "ends nearer",
        "ends farther",
        "nearer than the floor",
        "where the floor gives none",
    ):
        assert kind in said, kind
    assert ours[0] == []


WINDOW_STOP = 50  # the detection window's end (exclusive): its last bin is 49


def _tailed(rng, n, tail_to, gain=1.0):
    """A floor's frames whose return has a long weak tail to bin ``tail_to`` (exclusive),
    past the detection window for a matte floor; ``gain``: its brightness."""
    bins = np.arange(128)
    shape = np.exp(-0.5 * ((bins - 32.0) / 2.0) ** 2)
    shape += 0.02 * ((bins > 32) & (bins < tail_to))
    lam = 150.0 + gain * 2e4 * shape / shape.max()
    return rng.poisson(np.broadcast_to(lam, (n, 9, 128))).astype(np.float64)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_floor_to_learn_need_only_return_to_the_end_of_the_window(seed):
    """The matte floor's returns reach bin 57 (the last looked at); a glossy floor's, a
    brighter one (the test is only of floors no weaker), end at bin 48, inside the window
    but past its tolerance from the floor's: the strict test says it ends nearer, the new
    floor's test does not. A return that ends at bin 40 (an edge
    inside the window) fails both, and the new floor's reason names the window's end."""
    rng = np.random.default_rng(seed)
    floor = FloorGeometry.fit(_tailed(rng, 40, 60), WINDOW_STOP)
    assert np.all(floor.trail_mean > 56) and np.all(floor.window_last == WINDOW_STOP - 1)
    glossy, edge = _tailed(rng, 20, 49, gain=1.5), _tailed(rng, 20, 41, gain=1.5)
    for f in glossy:
        strict, within = floor.checks(f)
        assert any("ends nearer" in w for w in strict), strict
        assert within == [] and floor.check(f, within_window=True) == []
        assert floor.check(f) == strict
    for f in edge:
        strict, within = floor.checks(f)
        assert len(within) == 9 and all("ends nearer" in w for w in within), within
        assert all("window ends at 49.0" in w for w in within), within
        assert all("floor 5" in w for w in strict), strict
    for f in _tailed(rng, 10, 60):  # the floor itself: plane-like to both
        assert floor.checks(f) == ([], [])


def test_the_window_end_is_the_windows_own_when_the_bins_looked_at_are_clipped():
    """A window ending at bin 125 (``range_m`` near its maximum): the bins looked at stop
    at the histogram's end (128), and the window's last bin is still 124."""
    h = _tailed(np.random.default_rng(0), 10, 60)
    floor = FloorGeometry.fit(h, 125)
    assert np.all(floor.stops == 128) and np.all(floor.window_last == 124)
