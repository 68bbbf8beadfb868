import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection import preprocess
from robot_app.detection.ambient import ambient_level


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
