import numpy as np
import pytest
from sklearn.mixture import GaussianMixture

from robot_app.detection import SurfaceModel, preprocess
from robot_app.detection.mixture import SphericalMixture, aic


def _features(sweep):
    h = sweep.histograms[4:]  # skip the captures with the all-zero zone
    return preprocess(h).reshape(len(h), -1)


def test_log_density_agrees_with_sklearn(sweep):
    x = _features(sweep)
    for c in (1, 4, 12):
        gm = GaussianMixture(c, covariance_type="spherical", random_state=0).fit(x[::2])
        ours = SphericalMixture.from_sklearn(gm).log_density(x)
        ref = gm.score_samples(x)
        np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=0)


def test_zone_marginal_is_the_mixture_over_the_zone(sweep):
    x = _features(sweep)
    gm = GaussianMixture(5, covariance_type="spherical", random_state=0).fit(x[::2])
    m = SphericalMixture.from_sklearn(gm)
    zones, _ = m.group_log_density(x, 9)
    for z in (0, 4, 8):
        sub = GaussianMixture(5, covariance_type="spherical")
        sub.weights_, sub.covariances_ = gm.weights_, gm.covariances_
        sub.means_ = gm.means_[:, z * 60 : (z + 1) * 60]
        sub.precisions_cholesky_ = 1.0 / np.sqrt(gm.covariances_)
        np.testing.assert_allclose(
            zones[:, z], sub.score_samples(x[:, z * 60 : (z + 1) * 60]), rtol=1e-9
        )


def test_aic_uses_the_papers_parameter_count(sweep):
    x = _features(sweep)
    gm = GaussianMixture(3, covariance_type="spherical", random_state=0).fit(x)
    m = SphericalMixture.from_sklearn(gm)
    assert m.n_parameters == 3 * x.shape[1] + 6
    # scikit-learn counts one parameter fewer (weights sum to one): a constant offset.
    assert np.isclose(aic(m, x), gm.aic(x) + 2.0, rtol=1e-9)


def test_surface_model_scores_with_its_own_mixture(sweep):
    m = SurfaceModel().fit(sweep.histograms[40:100])
    feats = preprocess(sweep.histograms).reshape(159, -1)
    gm = GaussianMixture(m.n_components_, covariance_type="spherical")
    gm.weights_, gm.means_, gm.covariances_ = (
        m.mixture_.weights,
        m.mixture_.means,
        m.mixture_.variances,
    )
    gm.precisions_cholesky_ = 1.0 / np.sqrt(gm.covariances_)
    np.testing.assert_allclose(
        m.log_likelihood(sweep.histograms), gm.score_samples(feats), rtol=1e-9
    )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_spherical_sklearn_is_scikit_learns_fit_bit_for_bit(seed):
    """The reference path tells scikit-learn to skip its input and parameter checks (it
    checks the input itself): the fitted mixture must be exactly the one a plain fit gives."""
    from drivers.errors import ModelError
    from robot_app.detection.mixture import fit_spherical_sklearn

    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(0, 1, (60, 12)), rng.normal(3, 0.5, (40, 12))])
    for k in (1, 2, 4):
        ours = fit_spherical_sklearn(x, k)
        gm = GaussianMixture(k, covariance_type="spherical", random_state=0).fit(x)
        assert np.array_equal(ours.means, gm.means_) and np.array_equal(ours.weights, gm.weights_)
        assert np.array_equal(ours.variances, gm.covariances_)
    x[3, 4] = np.nan
    with pytest.raises(ModelError, match="non-finite"):
        fit_spherical_sklearn(x, 2)
