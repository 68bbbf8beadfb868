import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection import preprocess
from robot_app.detection.ambient import ambient_level
from robot_app.detection.preprocess import zone_features


def _hist(albedo=1.0, ambient=150.0):
    bins = np.arange(128)
    return ambient + albedo * 1e5 * np.exp(-0.5 * ((bins - 30) / 2.0) ** 2)


def test_ambient_removed_norm_gives_unit_l1_and_albedo_invariance():
    h = np.stack([_hist(1.0), _hist(3.0), _hist(1.0, ambient=900.0)])
    p = preprocess(h, trim=None)
    np.testing.assert_allclose(np.abs(p).sum(axis=1), 1.0)
    np.testing.assert_allclose(p[0], p[1], atol=1e-5)  # brighter surface, same shape
    np.testing.assert_allclose(p[0], p[2], atol=1e-5)  # brighter room, same shape


def test_raw_norm_divides_by_the_raw_histogram():
    h = _hist(1.0)
    p = preprocess(h, trim=None, norm="raw")
    np.testing.assert_allclose(p, (h - ambient_level(h)) / h.sum())


def test_trim_is_half_open_after_normalisation():
    h = _hist()
    full = preprocess(h, trim=None)
    np.testing.assert_array_equal(preprocess(h, trim=(13, 73)), full[13:73])


def test_ablation_switches():
    h = _hist()
    np.testing.assert_array_equal(preprocess(h, trim=None, ambient=False, normalize=False), h)
    np.testing.assert_allclose(preprocess(h, trim=None, normalize=False), h - ambient_level(h))


def test_all_zero_zone_stays_zero_without_warnings():
    h = np.zeros((2, 9, 128))
    h[:, :, 20] = 5.0
    h[0, 3] = 0.0  # the real sensor's zero-zone quirk
    p = preprocess(h)
    assert np.all(p[0, 3] == 0.0)
    assert np.isfinite(p).all()


def test_bad_input():
    with pytest.raises(ModelError, match="NaN"):
        preprocess(np.full((9, 128), np.nan))
    with pytest.raises(ModelError, match="negative"):
        preprocess(-np.ones((9, 128)))
    with pytest.raises(ModelError, match="trim"):
        preprocess(np.ones((9, 128)), trim=(50, 20))
    with pytest.raises(ModelError, match="trim"):
        preprocess(np.ones((9, 128)), trim=(0, 200))
    with pytest.raises(ModelError, match="norm"):
        preprocess(np.ones((9, 128)), norm="l2")
    with pytest.raises(ModelError, match="numeric"):
        preprocess(np.array([["a"] * 128]))


def test_norm_over_the_trim_ignores_what_lies_beyond():
    h = _hist()
    far = h.copy()
    far[100:110] += 5e4
    a = preprocess(h, trim=(13, 73), norm_range="trim")
    b = preprocess(far, trim=(13, 73), norm_range="trim")
    np.testing.assert_allclose(a, b, atol=1e-6)
    np.testing.assert_allclose(np.abs(a).sum(), 1.0)
    with pytest.raises(ModelError, match="norm_range"):
        preprocess(h, norm_range="window")


def zone_by_zone(h, trims, *, sigma, norm, norm_range, ambient=True, normalize=True):
    """The plain reference for ``zone_features``: each zone normalised and trimmed on its
    own. The ambient levels are the whole block's, as ``zone_features`` takes them: the
    mode of a row can move by ~1e-4 counts with the batch it is computed in (rounding in
    the matrix products picks another fine-grid point), which is not under test here."""
    out = h - ambient_level(h, sigma)[..., None] if ambient else h
    parts = []
    for z, (a, b) in enumerate(trims):
        v = out[:, z]
        if normalize:
            basis = v if norm == "ambient_removed" else h[:, z]
            if norm_range == "trim":
                basis = basis[:, a:b]
            l1 = np.abs(basis).sum(axis=1, keepdims=True)
            v = np.divide(v, l1, out=v.copy(), where=l1 > 0)
        parts.append(v[:, a:b])
    return np.concatenate(parts, axis=1)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize("norm", ["ambient_removed", "raw"])
@pytest.mark.parametrize("norm_range", ["histogram", "trim"])
def test_zone_features_equal_a_zone_by_zone_preprocess(seed, norm, norm_range):
    rng = np.random.default_rng(seed)
    n, n_zones, n_bins = 5, 9, 128
    h = rng.poisson(rng.uniform(5, 2000, (n, n_zones, 1)), (n, n_zones, n_bins)).astype(float)
    h[:, :, 25:35] += rng.uniform(0, 5e4, (n, n_zones, 1))
    h[0, 4] = 0.0  # an all-zero zone: its norm is zero
    h[1, 2] = 7.0  # a constant zone: zero once the ambient level is removed
    starts = rng.integers(0, 60, n_zones)
    trims = tuple((int(a), int(a + w)) for a, w in zip(starts, rng.integers(1, 60, n_zones)))
    opts = {"norm": norm, "norm_range": norm_range, "sigma": float(rng.choice([2.5, 5.0]))}
    for switches in ({}, {"ambient": False}, {"normalize": False}):
        ours = zone_features(h, trims, **opts, **switches)
        # bit for bit: the same sums in the same order (the mixtures' EM can carry a
        # last-bit difference in the features to 1e-9 in their weights)
        np.testing.assert_array_equal(ours, zone_by_zone(h, trims, **opts, **switches))


def test_zone_features_leave_the_input_alone():
    h = np.random.default_rng(4).poisson(300.0, (2, 9, 128)).astype(float)
    before = h.copy()
    trims = ((13, 73),) * 9
    for ambient in (True, False):
        zone_features(h, trims, ambient=ambient, normalize=False)[:] = -1.0
        zone_features(h, trims, ambient=ambient)[:] = -1.0
    np.testing.assert_array_equal(h, before)


def test_zone_features_bad_input():
    h = np.ones((2, 9, 128))
    trims = ((13, 73),) * 9
    with pytest.raises(ModelError, match="one trim per zone"):
        zone_features(h, trims[:8])
    with pytest.raises(ModelError, match=r"\(n, zones, bins\)"):
        zone_features(h[0], trims)
    with pytest.raises(ModelError, match="trim of zone 3"):
        zone_features(h, trims[:3] + ((50, 200),) + trims[4:])
    with pytest.raises(ModelError, match="trim of zone 0"):
        zone_features(h, ((20, 20),) + trims[1:])
    with pytest.raises(ModelError, match="norm must"):
        zone_features(h, trims, norm="l2")
    with pytest.raises(ModelError, match="norm_range"):
        zone_features(h, trims, norm_range="window")
    with pytest.raises(ModelError, match="sigma"):
        zone_features(h, trims, sigma=0.0)
    with pytest.raises(ModelError, match="NaN"):
        zone_features(np.full((2, 9, 128), np.nan), trims)
