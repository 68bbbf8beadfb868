import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection import SurfaceModel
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
    a = SurfaceModel(random_state=7).fit(h)
    b = SurfaceModel(random_state=7).fit(h)
    np.testing.assert_array_equal(a.mixture_.means, b.mixture_.means)
    np.testing.assert_array_equal(a.log_likelihood(h), b.log_likelihood(h))


def test_aic_finds_the_number_of_surfaces():
    # Three surfaces seen from the same pose: pulses at different shapes (known truth).
    rng = np.random.default_rng(2)
    h = np.concatenate(
        [synthetic_frames(30, rng, peak_bin=p, counts=2e6) for p in (25.0, 32.0, 40.0)]
    )
    m = SurfaceModel(components=range(1, 8)).fit(h)
    assert m.n_components_ == 3


def test_components_are_capped_by_the_frames():
    h = synthetic_frames(6, np.random.default_rng(3))
    m = SurfaceModel().fit(h)
    assert m.components_tried_.max() <= 6 - 2  # 5 folds of 6 frames: smallest train is 4
    with pytest.raises(ModelError, match="at least 2 frames"):
        SurfaceModel().fit(h[:1])


def test_achieved_false_positive_rate_on_held_out_planar_frames():
    rng = np.random.default_rng(4)
    fit = synthetic_frames(100, rng, albedo_sd=0.2)
    held = synthetic_frames(3000, rng, albedo_sd=0.2)
    m = SurfaceModel(target_fpr=0.05).fit(fit)
    fpr = m.is_deviation(held).mean()
    # Conformal guarantee: <= target on exchangeable frames; the folds make it conservative.
    assert 0.0 < fpr <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 3000)
    p = m.deviation_probability(held)
    assert p.min() >= 0.0 and p.max() <= 1.0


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
    paper = SurfaceModel(trim=(13, 45)).fit(fit)
    assert paper.is_deviation(far).mean() > 0.9
    ranged = SurfaceModel(trim=(13, 45), norm_range="trim").fit(fit)
    assert ranged.is_deviation(far).mean() < 0.1
    assert ranged.is_deviation(near).mean() > 0.9


def test_score_returns_everything_consistently():
    rng = np.random.default_rng(7)
    m = SurfaceModel().fit(synthetic_frames(40, rng))
    h = synthetic_frames(5, rng, bump_zone=2, bump_counts=5e4)
    s = m.score(h)
    np.testing.assert_array_equal(s["log_likelihood"], m.log_likelihood(h))
    np.testing.assert_array_equal(s["deviation_probability"], m.deviation_probability(h))
    np.testing.assert_array_equal(s["is_deviation"], m.is_deviation(h))
    np.testing.assert_array_equal(s["zone_log_likelihood"], m.zone_log_likelihood(h))


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros((9, 128)), r"pass H\[None\]"),
        (np.zeros((2, 9, 100)), "fitted on"),
        (np.zeros((2, 8, 128)), "fitted on"),
        (np.full((2, 9, 128), np.nan), "NaN"),
    ],
)
def test_odd_shapes_and_values(bad, message):
    m = SurfaceModel().fit(synthetic_frames(20, np.random.default_rng(8)))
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
