import logging

import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection import PeakModel, SurfaceModel, bin_to_range, zone_trims_for_range
from robot_app.detection.mixture import aic, fit_spherical
from tests.conftest import synthetic_frames


def test_unfitted_use_is_a_clear_error():
    m = SurfaceModel()
    for call in (m.log_likelihood, m.deviation_probability, m.is_deviation, m.zone_log_likelihood):
        with pytest.raises(ModelError, match="not fitted"):
            call(np.zeros((1, 9, 128)))
    with pytest.raises(ModelError, match="not fitted"):
        m.save("never.npz")


def test_constructor_only_stores_and_fit_returns_self():
    m = SurfaceModel(trim=(13, 60), sigma=4.0, components=[1, 2], target_fpr=0.1, random_state=3)
    assert (m.trim, m.sigma, m.components, m.target_fpr, m.random_state) == (
        (13, 60),
        4.0,
        [1, 2],
        0.1,
        3,
    )
    assert not hasattr(m, "mixture_")
    h = synthetic_frames(20, np.random.default_rng(0))
    assert m.fit(h) is m
    assert m.n_components_ in (1, 2)


def test_deterministic_for_a_seed():
    h = synthetic_frames(40, np.random.default_rng(1), albedo_sd=0.3)
    a = SurfaceModel(random_state=7, components=range(1, 5)).fit(h)
    b = SurfaceModel(random_state=7, components=range(1, 5)).fit(h)
    np.testing.assert_array_equal(a.mixture_.means, b.mixture_.means)
    np.testing.assert_array_equal(a.log_likelihood(h), b.log_likelihood(h))


def test_components_are_capped_by_the_frames():
    h = synthetic_frames(6, np.random.default_rng(3))
    m = SurfaceModel().fit(h)
    assert m.components_tried_.max() <= 6 - 2  # 5 folds of 6 frames: smallest train is 4
    for few in (1, 2, 3):
        with pytest.raises(ModelError, match="fit needs more frames"):
            SurfaceModel().fit(h[:few])
    SurfaceModel().fit(h[:4])
    SurfaceModel(selection="bic").fit(h[:3])


@pytest.mark.slow
def test_deviations_score_low_and_zone_marginals_say_where():
    rng = np.random.default_rng(5)
    m = SurfaceModel().fit(synthetic_frames(60, rng))
    planar = synthetic_frames(50, rng)
    obj = synthetic_frames(50, rng, bump_zone=6, bump_bin=45, bump_counts=2e4)
    assert m.log_likelihood(obj).max() < m.log_likelihood(planar).min()
    assert m.is_deviation(obj).all()
    drop = m.zone_log_likelihood(planar).mean(0) - m.zone_log_likelihood(obj).mean(0)
    assert int(np.argmax(drop)) == 6
    zp = m.zone_deviation_probability(obj)
    assert zp.shape == (50, 9) and np.all(zp[:, 6] >= zp.max(axis=1) - 1e-12)


def test_trim_bounds_the_range_only_with_the_norm_over_the_trim():
    rng = np.random.default_rng(6)
    fit = synthetic_frames(60, rng)
    far = synthetic_frames(200, rng, bump_zone=4, bump_bin=90, bump_counts=2e4)
    near = synthetic_frames(200, rng, bump_zone=4, bump_bin=40, bump_counts=2e4)
    # The paper's order (normalise everything, then trim): a return beyond the window
    # changes the norm and is still detected.
    paper = SurfaceModel(trim=(13, 45), components=[1, 2]).fit(fit)
    assert paper.is_deviation(far).mean() > 0.9
    ranged = SurfaceModel(trim=(13, 45), norm_range="trim", components=[1, 2]).fit(fit)
    assert ranged.is_deviation(far).mean() < 0.1
    assert ranged.is_deviation(near).mean() > 0.9


def test_score_returns_everything_consistently():
    rng = np.random.default_rng(7)
    m = SurfaceModel(components=[1, 2]).fit(synthetic_frames(40, rng))
    h = synthetic_frames(5, rng, bump_zone=2, bump_counts=5e4)
    s = m.score(h)
    np.testing.assert_array_equal(s["log_likelihood"], m.log_likelihood(h))
    np.testing.assert_array_equal(s["deviation_probability"], m.deviation_probability(h))
    np.testing.assert_array_equal(s["is_deviation"], m.is_deviation(h))
    np.testing.assert_array_equal(s["zone_log_likelihood"], m.zone_log_likelihood(h))


@pytest.fixture(scope="module")
def small_model():
    return SurfaceModel(components=[1, 2]).fit(synthetic_frames(20, np.random.default_rng(8)))


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros((9, 128)), r"pass H\[None\]"),
        (np.zeros((2, 9, 100)), "fitted on"),
        (np.zeros((2, 8, 128)), "fitted on"),
        (np.full((2, 9, 128), np.nan), "NaN"),
    ],
)
def test_odd_shapes_and_values(small_model, bad, message):
    m = small_model
    with pytest.raises(ModelError, match=message):
        m.log_likelihood(bad)


def test_bad_parameters_are_named():
    h = synthetic_frames(20, np.random.default_rng(9))
    with pytest.raises(ModelError, match="target_fpr"):
        SurfaceModel(target_fpr=1.5).fit(h)
    with pytest.raises(ModelError, match="trim"):
        SurfaceModel(trim=(80, 20)).fit(h)
    with pytest.raises(ModelError, match="norm"):
        SurfaceModel(norm="max").fit(h)
    with pytest.raises(ModelError, match="component"):
        SurfaceModel(components=[50]).fit(h)
    with pytest.raises(ModelError, match="selection"):
        SurfaceModel(selection="hqic").fit(h)
    with pytest.raises(ModelError, match="conformal"):
        SurfaceModel(conformal="full").fit(h)
    with pytest.raises(ModelError, match="sigma"):
        SurfaceModel(sigma="abc").fit(h)
    with pytest.raises(ModelError, match="random_state"):
        SurfaceModel(random_state=1.5).fit(h)


@pytest.mark.parametrize("shape", [(0, 9, 128), (3, 0, 128), (3, 9, 0)])
def test_empty_input_is_a_model_error(shape):
    with pytest.raises(ModelError, match=r"no histograms|none to fit"):
        SurfaceModel().fit(np.zeros(shape))
    m = SurfaceModel(components=[1]).fit(synthetic_frames(10, np.random.default_rng(0)))
    if shape[1:] == (9, 128):
        with pytest.raises(ModelError, match="no histograms"):
            m.score(np.zeros(shape))


def test_bic_and_cv_find_the_number_of_surfaces():
    # Three surfaces seen from the same pose (known truth), shuffled. BIC finds three in
    # the full model and every fold model. With the variance floor far below the spread
    # (reg_covar=1e-9) so does held-out likelihood; with scikit-learn's 1e-6, which is
    # above these frames' shot noise, more components predict held-out frames better and
    # it takes more (a density choice, not a count of surfaces).
    rng = np.random.default_rng(2)
    h = np.concatenate(
        [synthetic_frames(30, rng, peak_bin=p, counts=2e6) for p in (25.0, 32.0, 40.0)]
    )
    h = h[rng.permutation(len(h))]
    for sel, reg in (("bic", 1e-6), ("bic", 1e-9), ("cv", 1e-9)):
        m = SurfaceModel(components=range(1, 8), selection=sel, reg_covar=reg).fit(h)
        assert m.n_components_ == 3, (sel, reg)
        assert m.fold_components_.tolist() == [3] * 5, (sel, reg)


def test_aic_is_kept_exactly_for_the_papers_tables():
    h = synthetic_frames(30, np.random.default_rng(11), albedo_sd=0.2)
    m = SurfaceModel(selection="aic", components=range(1, 6)).fit(h)
    x = m._features(h, fitting=False)
    expect = [aic(fit_spherical(x, c, random_state=0), x) for c in range(1, 6)]
    np.testing.assert_allclose(m.aic_, expect, rtol=1e-12)
    assert m.n_components_ == 1 + int(np.argmin(expect))
    np.testing.assert_array_equal(m.criterion_, m.aic_)


def test_a_choice_at_the_end_of_the_range_warns(caplog):
    rng = np.random.default_rng(2)
    h = np.concatenate(
        [synthetic_frames(20, rng, peak_bin=p, counts=2e6) for p in (25.0, 32.0, 40.0)]
    )
    h = h[rng.permutation(len(h))]  # contiguous folds: each must see every surface
    with caplog.at_level(logging.WARNING, logger="robot_app.detection.detector"):
        m = SurfaceModel(components=[1, 2]).fit(h)
    assert m.n_components_ == 2
    assert "the largest tried" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="robot_app.detection.detector"):
        SurfaceModel(components=range(1, 6)).fit(h)
    assert "the largest tried" not in caplog.text


def _fpr_over_draws(conformal, n, draws, alpha, seed):
    rng = np.random.default_rng(seed)
    rates = []
    for _ in range(draws):
        fit = synthetic_frames(n, rng, albedo_sd=0.2)
        test = synthetic_frames(200, rng, albedo_sd=0.2)
        m = SurfaceModel(
            trim=(24, 36), components=[1, 2], selection="bic", conformal=conformal, target_fpr=alpha
        )
        s = m.fit(fit).score(test)
        assert np.array_equal(s["is_deviation"], s["p_value"] <= alpha)
        rates.append(s["is_deviation"].mean())
    return np.array(rates)


@pytest.mark.slow
@pytest.mark.parametrize(("conformal", "seed"), [("cross", 21), ("split", 22)])
def test_false_positive_rate_holds_over_calibration_draws(conformal, seed):
    # The guarantee is marginal over calibration sets: the mean over draws. 40 frames:
    # p-values step by 1/41 (cross) or 1/21 (split), so the exact level at 0.1 is 4/41 or
    # 2/21. Per draw the rate spreads (sd 0.035-0.05 cross, 0.06-0.08 split, measured over
    # seeds 1-4); the margin is three standard errors of the mean of the draws, from
    # their own spread. Cross-conformal runs up to ~0.02 conservative at 40 frames.
    rates = _fpr_over_draws(conformal, 40, 20, 0.1, seed)
    level = (4 / 41) if conformal == "cross" else (2 / 21)
    se = rates.std(ddof=1) / np.sqrt(len(rates))
    assert rates.mean() <= level + 3 * se + 0.005, (rates.mean(), se)
    assert rates.mean() >= level - 3 * se - 0.02, (rates.mean(), se)  # not trivially low


def test_score_keys_and_their_relations():
    rng = np.random.default_rng(7)
    m = SurfaceModel(target_fpr=0.1).fit(synthetic_frames(40, rng))
    h = np.concatenate(
        [synthetic_frames(20, rng), synthetic_frames(5, rng, bump_zone=2, bump_counts=5e4)]
    )
    s = m.score(h)
    assert set(s) == {
        "log_likelihood",
        "zone_log_likelihood",
        "p_value",
        "log_p_value",
        "zone_p_value",
        "deviation_probability",
        "is_deviation",
        "zone_deviation_probability",
    }
    assert s["p_value"].shape == (25,) and s["zone_p_value"].shape == (25, 9)
    # the tail-modelled log p-value: never above log(p), below log(1/41) beyond the refs
    assert np.all(s["log_p_value"] <= np.log(s["p_value"]) + 1e-12)
    assert s["log_p_value"][20:].max() < np.log(1 / 41)
    np.testing.assert_array_equal(s["deviation_probability"], 1.0 - s["p_value"])
    np.testing.assert_array_equal(s["zone_deviation_probability"], 1.0 - s["zone_p_value"])
    np.testing.assert_array_equal(s["is_deviation"], s["p_value"] <= 0.1)
    grid = s["p_value"] * 41
    np.testing.assert_allclose(grid, np.round(grid))  # ranks among 40 reference frames
    assert s["p_value"].min() >= 1 / 41 and s["p_value"].max() <= 1.0
    assert s["is_deviation"][20:].all()
    assert np.argmin(s["zone_p_value"][20:].mean(0)) == 2


def test_fit_keeps_the_constructor_parameters_and_clone_works():
    from sklearn.base import clone

    m = SurfaceModel(trim=[13, 60], components=range(1, 4), random_state=np.int64(3))
    m.fit(synthetic_frames(20, np.random.default_rng(0)))
    assert m.trim == [13, 60] and m.trim_ == (13, 60)
    c = clone(m)
    assert not hasattr(c, "mixture_")
    assert c.get_params(deep=True) == m.get_params(deep=True)
    assert c.set_params(target_fpr=0.2) is c and c.target_fpr == 0.2
    with pytest.raises(ModelError, match="no parameter"):
        c.set_params(bogus=1)
    p = PeakModel(window=[13, 60], components=[1, 2]).fit(
        synthetic_frames(20, np.random.default_rng(1))
    )
    assert p.window == [13, 60] and p.window_ == (13, 60)
    assert clone(p).get_params() == p.get_params()


def test_per_zone_trims_from_a_range():
    trims = zone_trims_for_range(0.4)
    assert len(trims) == 9
    for z, (start, stop) in enumerate(trims):
        assert start == 13
        assert bin_to_range(stop - 1, zone=z) <= 0.4 < bin_to_range(stop, zone=z)
    assert len({t[1] for t in trims}) > 1  # the zones differ
    rng = np.random.default_rng(12)
    m = SurfaceModel(trim=trims, norm_range="trim", components=range(1, 4)).fit(
        synthetic_frames(30, rng)
    )
    assert m.trim_ == trims and m.mixture_.n_features == sum(b - a for a, b in trims)
    far = synthetic_frames(50, rng, bump_zone=4, bump_bin=trims[4][1] + 3, bump_counts=2e4)
    near = synthetic_frames(50, rng, bump_zone=4, bump_bin=trims[4][1] - 8, bump_counts=2e4)
    assert m.is_deviation(far).mean() < 0.2
    assert m.is_deviation(near).mean() > 0.9
    s = m.summary()
    assert s["trim"] == [list(t) for t in trims]
    assert all(0.4 - 1 / 69.0 <= r <= 0.4 for r in s["range_m"])  # one bin
    with pytest.raises(ModelError, match="zone 3"):
        SurfaceModel(trim=[(13, 40)] * 3 + [(50, 20)] + [(13, 40)] * 5).fit(
            synthetic_frames(20, rng)
        )
    with pytest.raises(ModelError, match="one pair per zone"):
        SurfaceModel(trim=[(13, 40)] * 4).fit(synthetic_frames(20, rng))


def test_summary_and_fingerprint():
    rng = np.random.default_rng(13)
    h = synthetic_frames(30, rng)
    m = SurfaceModel(trim=(13, 60), components=range(1, 4)).fit(h)
    s = m.summary()
    for key in (
        "n_components",
        "selection",
        "target_fpr",
        "n_frames",
        "trim",
        "range_m",
        "expected_fpr",
        "fold_components",
        "fingerprint",
    ):
        assert key in s, key
    assert s["n_frames"] == 30 and s["selection"] == "cv" and s["trim"] == [13, 60]
    assert s["expected_fpr"] == pytest.approx(1 / 31)
    fp = m.fingerprint()
    assert len(fp) == 64 and int(fp, 16) >= 0 and s["fingerprint"] == fp
    assert SurfaceModel(trim=(13, 60), components=range(1, 4)).fit(h).fingerprint() == fp
    m.target_fpr = 0.1
    assert m.fingerprint() != fp


def test_a_failed_refit_leaves_no_stale_model():
    m = SurfaceModel(components=[1, 2]).fit(synthetic_frames(20, np.random.default_rng(14)))
    with pytest.raises(ModelError):
        m.fit(np.zeros((20, 9, 128)))
    with pytest.raises(ModelError, match="not fitted"):
        m.score(synthetic_frames(2, np.random.default_rng(15)))


@pytest.mark.parametrize("statistic", ["min_zone", "joint"])
def test_p_value_is_the_documented_cross_conformal_rank(statistic):
    rng = np.random.default_rng(16)
    fit = synthetic_frames(25, rng)
    m = SurfaceModel(trim=(20, 40), components=[1, 2], frame_statistic=statistic).fit(fit)
    q = np.concatenate(
        [synthetic_frames(6, rng), synthetic_frames(3, rng, bump_zone=5, bump_counts=2e4)]
    )
    x = m._features(q, fitting=False)
    count = np.zeros(len(q))
    for k, fm in enumerate(m.fold_mixtures_):
        zone, joint = fm.group_log_density(x, 9)
        if statistic == "joint":
            t = joint
        else:
            t = ((zone - m.fold_zone_center_[k]) / m.fold_zone_scale_[k]).min(axis=1)
        ref = m.calibration_statistic_[m.calibration_fold_ == k]
        count += (ref[None, :] <= t[:, None]).sum(axis=1)
    np.testing.assert_allclose(m.score(q)["p_value"], (1 + count) / 26)
    # each fold's zone scale comes from its own training frames, not its held-out fold
    k = 0
    train = np.flatnonzero(m.calibration_fold_ != k)
    zt, _ = m.fold_mixtures_[k].group_log_density(m._features(fit, fitting=False)[train], 9)
    np.testing.assert_allclose(m.fold_zone_center_[k], zt.mean(axis=0))
