import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from drivers.errors import ModelError
from robot_app.detection import ambient as ambient_mod
from robot_app.detection import ambient_level
from robot_app.detection.ambient import kde_density, kde_mode


def brute_force_mode(h: np.ndarray, sigma: float = 5.0) -> float:
    """Exact density on a 0.25-count grid around every value, then a bounded 1-D search."""
    grid = np.unique(
        np.concatenate([np.arange(v - 6 * sigma, v + 6 * sigma, 0.25) for v in np.unique(h)])
    )
    f = kde_density(h, grid, sigma)
    best_x, best_f = None, -np.inf
    for i in np.argsort(f)[-8:]:
        r = minimize_scalar(
            lambda x: -kde_density(h, np.array([x]), sigma)[0],
            bounds=(grid[i] - 0.5, grid[i] + 0.5),
            method="bounded",
            options={"xatol": 1e-7},
        )
        if -r.fun > best_f:
            best_x, best_f = r.x, -r.fun
    return best_x


def test_matches_brute_force_on_real_histograms(sweep):
    rng = np.random.default_rng(0)
    rows = sweep.histograms.reshape(-1, 128)[rng.choice(159 * 9, 120, replace=False)]
    ours = ambient_level(rows)
    truth = np.array([brute_force_mode(r.astype(float)) for r in rows])
    assert np.max(np.abs(ours - truth)) < 0.1


@pytest.mark.parametrize("seed", [1, pytest.param(2, marks=pytest.mark.slow)])  # 2: one more draw
def test_matches_brute_force_on_bumpy_synthetic(seed):
    # High ambient (sunlight) gives many near-equal local modes: the hard case.
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(150):
        h = rng.poisson(rng.uniform(0, 3000), 128).astype(float)
        pk = rng.integers(15, 100)
        n = len(h[pk : pk + 40])
        h[pk : pk + 40] += rng.uniform(0, 5e4) * np.exp(-np.arange(n) / rng.uniform(1, 20))
        rows.append(h)
    rows = np.array(rows)
    assert_modes(rows, ambient_level(rows), 5.0, tol=0.1)


def assert_modes(rows, ours, sigma, tol):
    """Each of ``ours`` is within ``tol`` of the brute-force mode, or a tied mode elsewhere."""
    for r, x in zip(rows, ours):
        truth = brute_force_mode(r, sigma)
        if abs(x - truth) < tol:
            continue
        f_ours, f_truth = kde_density(r, np.array([x, truth]), sigma)
        assert f_ours >= f_truth * (1 - 1e-9), (r, x, truth, f_ours, f_truth)


def test_bimodal_picks_the_denser_cluster():
    h = np.r_[np.full(40, 100.0), np.full(41, 300.0), np.linspace(1000, 9000, 47)]
    assert ambient_level(h) == pytest.approx(300.0, abs=1e-3)


def test_constant_and_zero_histograms():
    assert ambient_level(np.full(128, 7.0)) == pytest.approx(7.0, abs=1e-6)
    assert ambient_level(np.zeros(128)) == pytest.approx(0.0, abs=1e-6)


def test_shift_equivariant_and_leading_shape():
    rng = np.random.default_rng(3)
    h = rng.poisson(180, (2, 3, 128)).astype(float)
    h[..., 30:40] += 5e4
    a = ambient_level(h)
    assert a.shape == (2, 3)
    np.testing.assert_allclose(ambient_level(h + 1000.0), a + 1000.0, atol=1e-3)


def test_bad_input_is_refused():
    with pytest.raises(ModelError, match="NaN"):
        ambient_level(np.array([1.0, np.nan, 3.0]))
    with pytest.raises(ModelError, match="sigma"):
        ambient_level(np.ones(128), sigma=0.0)
    with pytest.raises(ModelError, match="bins axis"):
        ambient_level(np.float64(3.0))


@pytest.mark.parametrize("sigma", [1.0, 2.5, 7.0, 20.0])
def test_matches_brute_force_for_other_bandwidths(sigma):
    # Values no longer sit on the binned cells: the exact Newton finish must take over.
    rng = np.random.default_rng(int(sigma * 10))
    rows = rng.poisson(rng.uniform(5, 2000, (25, 1)), (25, 128)).astype(float)
    rows[:, 40:50] += rng.uniform(0, 1e4, (25, 1))
    assert_modes(rows, ambient_level(rows, sigma), sigma, tol=0.02 * sigma)


@pytest.mark.parametrize("n_bins", [1, 2, 3, 17, 129])
def test_any_number_of_bins(n_bins):
    rng = np.random.default_rng(n_bins)
    rows = rng.poisson(120, (6, n_bins)).astype(float) + rng.uniform(0, 1, (6, n_bins))
    assert_modes(rows, ambient_level(rows), 5.0, tol=0.1)


def _frames(rng, n):
    h = rng.poisson(rng.uniform(5, 3000, (n, 9, 1)), (n, 9, 128)).astype(float)
    h[..., 30:40] += rng.uniform(0, 5e4, (n, 9, 1))
    return h


@pytest.mark.parametrize("sigma", [5.0, 2.5])
def test_the_recent_frames_memory_changes_no_result(sigma):
    # kde_mode remembers the last few small inputs; every answer must be what the
    # computation itself gives (_mode_rows, never remembered), bit for bit.
    frames = _frames(np.random.default_rng(5), 2 * ambient_mod._RECENT.size + 3)
    fresh = [ambient_mod._mode_rows(f, sigma) for f in frames]
    for _ in range(2):  # the second pass asks again: the oldest have been forgotten
        for f, want in zip(frames, fresh):
            for _ in range(3):  # and straight after: remembered
                got = kde_mode(f, sigma)
                np.testing.assert_array_equal(got, want)
                got[:] = -1.0  # the caller's copy: what is remembered stays
    f = frames[0]
    np.testing.assert_array_equal(kde_mode(f, 2 * sigma), ambient_mod._mode_rows(f, 2 * sigma))
    np.testing.assert_array_equal(  # the same values in another shape
        kde_mode(f.reshape(3, 384), sigma),
        ambient_mod._mode_rows(f.reshape(3, 384), sigma),
    )
    big = frames.reshape(-1, 128)  # more rows than are remembered: computed in chunks
    np.testing.assert_array_equal(kde_mode(big, sigma), ambient_mod._mode_rows(big, sigma))


def test_a_row_whose_mode_is_in_its_second_region_keeps_its_place():
    # Row 0: the fullest 2-sigma window (ten values spread over it) is not the densest
    # point (nine equal values), so row 0's only contender lies in its second region,
    # listed after every row's first. Each row's mode must still land in its own place.
    spread = np.r_[np.arange(100.0, 110.0), np.full(9, 200.0), 300.0]
    flat = np.r_[49.0, 51.0, 52.0, np.full(17, 50.0)]
    for rows in (np.stack([spread, flat]), np.stack([flat, spread, flat])):
        for sigma in (5.0, 4.0):  # on the cells, and off them (the exact finish)
            alone = np.array([kde_mode(r[None], sigma)[0] for r in rows])
            assert alone[rows[:, 12] == 200.0] == pytest.approx(200.0, abs=0.05)
            # (a batch can move a mode by ~1e-4 counts: rounding in its matrix products)
            np.testing.assert_allclose(ambient_mod._mode_rows(rows, sigma), alone, atol=1e-3)
