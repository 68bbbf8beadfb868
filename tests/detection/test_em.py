"""The numpy EM against scikit-learn's GaussianMixture, and the stacked scoring against
each mixture's own."""

from __future__ import annotations

import numpy as np
import pytest
import sklearn.utils._array_api as sk_array_api
from sklearn.mixture import GaussianMixture

from robot_app.detection import em, preprocess
from robot_app.detection.mixture import MixtureStack, SphericalMixture, fit_spherical

# scikit-learn 1.7+ has its own log-sum-exp, which em copies operation for operation:
# there the fits are the same bit for bit; with an older one, to rounding.
BITWISE = hasattr(sk_array_api, "_logsumexp")


def _same(ours: SphericalMixture, gm: GaussianMixture) -> None:
    for a, b in ((ours.weights, gm.weights_), (ours.means, gm.means_)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(ours.variances, gm.covariances_, rtol=1e-12)
    if BITWISE:
        assert np.array_equal(ours.weights, gm.weights_)
        assert np.array_equal(ours.means, gm.means_)
        assert np.array_equal(ours.variances, gm.covariances_)


@pytest.fixture(scope="module")
def real_features(sweep):
    h = sweep.histograms[4:]
    return preprocess(h).reshape(len(h), -1)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_fits_as_scikit_learn_on_real_captures(real_features, seed):
    rng = np.random.default_rng(seed)
    for n in (16, 48):
        x = real_features[np.sort(rng.choice(len(real_features), n, replace=False))]
        sub = em.Subset(x)
        for c in (1, 2, 3, 5, 8):
            out = em.fit(sub, c, random_state=seed, reg_covar=1e-6, n_init=1, max_iter=100)
            assert out is not None
            gm = GaussianMixture(c, covariance_type="spherical", random_state=seed).fit(x)
            assert out.converged == gm.converged_
            _same(SphericalMixture(out.weights, out.means, out.variances), gm)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_same_fits_with_restarts_few_iterations_and_soft_responsibilities(seed):
    """Overlapping blobs in few dimensions: soft responsibilities, many EM iterations."""
    rng = np.random.default_rng(seed)
    x = np.concatenate([rng.normal(0, 1, (60, 3)), rng.normal(1.5, 0.7, (40, 3))])
    for c, n_init, max_iter in ((2, 1, 100), (3, 3, 100), (4, 2, 3)):
        kw = dict(random_state=seed, reg_covar=1e-6, n_init=n_init, max_iter=max_iter)
        gm = GaussianMixture(c, covariance_type="spherical", **kw).fit(x)
        _same(fit_spherical(x, c, **kw), gm)
        out = em.fit(em.Subset(x), c, **kw)
        assert out is not None and out.converged == gm.converged_
    assert not out.converged  # 3 iterations are not enough here


def test_a_decision_too_close_to_call_is_left_to_scikit_learn():
    """Points at -1, 0 and 1: with centres at -1 and 1 the middle point is equally far
    from both, and only scikit-learn's own arithmetic settles which it joins. There
    em gives up (None) and fit_spherical is scikit-learn's fit, whatever the seed."""
    x = np.zeros((9, 4))
    x[:, 0] = np.repeat([-1.0, 0.0, 1.0], 3)
    x[:, 1] = np.tile([0.0, 1e-3, -1e-3], 3)  # distinct frames, still symmetric
    gave_up = 0
    for seed in range(12):
        out = em.fit(em.Subset(x), 2, random_state=seed, reg_covar=1e-6, n_init=1, max_iter=100)
        gave_up += out is None
        gm = GaussianMixture(2, covariance_type="spherical", random_state=seed).fit(x)
        ours = fit_spherical(x, 2, random_state=seed)
        np.testing.assert_allclose(ours.means, gm.means_, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(ours.weights, gm.weights_, rtol=1e-12)
    assert gave_up > 0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_stack_scores_as_each_mixture_alone(real_features, seed):
    rng = np.random.default_rng(seed)
    x = real_features
    mixtures = [
        SphericalMixture.from_sklearn(
            GaussianMixture(c, covariance_type="spherical", random_state=seed).fit(
                x[rng.choice(len(x), 40, replace=False)]
            )
        )
        for c in (1, 3, 2, 5)
    ]
    sizes = (60, 50, 60, 70, 40, 60, 80, 60, 60)  # unequal zones: 540 features as well
    for groups in (9, sizes, (540,)):
        zone, joint = MixtureStack(mixtures, groups).scores(x)
        assert zone.shape == (4, len(x), 9 if groups == 9 else len(groups))
        for i, m in enumerate(mixtures):
            z, j = m.group_log_density(x, groups)
            np.testing.assert_allclose(zone[i], z, rtol=1e-12)
            np.testing.assert_allclose(joint[i], j, rtol=1e-12)
            np.testing.assert_allclose(joint[i], m.log_density(x), rtol=1e-12)
    one, _ = MixtureStack(mixtures, 9).scores(x[:1])  # a lone frame: the same numbers
    np.testing.assert_allclose(one[:, 0], MixtureStack(mixtures, 9).scores(x)[0][:, 0], rtol=1e-12)
