"""Spherical Gaussian mixtures: fitting with scikit-learn's EM, scoring with numpy.

The paper (Eq. 3) models a flattened pre-processed frame with ``c`` components, each with
a mean per bin, one variance and a weight. ``SphericalMixture`` holds exactly that and
scores it with vectorised numpy (it agrees with ``GaussianMixture.score_samples`` to
1e-9 relative; a test checks). It also gives exact marginals over groups of dimensions:
the marginal of a spherical mixture over a zone's bins is the mixture of the same weights,
the zone's slice of the means and the same variances; that tells the robot *where* a
deviation is.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture

from drivers.errors import ModelError

log = logging.getLogger(__name__)

_CHUNK_ELEMENTS = 1 << 21  # bounds the (rows, components, features) temporaries


@dataclass(frozen=True)
class SphericalMixture:
    """A fitted mixture: ``weights (c,)``, ``means (c, k)``, ``variances (c,)``."""

    weights: np.ndarray
    means: np.ndarray
    variances: np.ndarray

    @property
    def n_components(self) -> int:
        return int(self.weights.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.means.shape[1])

    @property
    def n_parameters(self) -> int:
        """The paper's parameter count ``k*c + 2*c`` (means, variances, weights)."""
        return self.n_features * self.n_components + 2 * self.n_components

    def log_density(self, x: np.ndarray) -> np.ndarray:
        """Log-density of each row of ``x (n, k)``; returns ``(n,)``."""
        return self.group_log_density(x, 1)[1]

    def group_log_density(self, x: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
        """Marginal log-densities over ``n_groups`` equal, contiguous groups of features.

        Returns ``(per_group (n, n_groups), joint (n,))``.
        """
        x = np.asarray(x, dtype=np.float64)
        n, k = x.shape
        if k != self.n_features:
            raise ModelError(f"expected {self.n_features} features, got {k}")
        if k % n_groups:
            raise ModelError(f"{k} features do not split into {n_groups} equal groups")
        size = k // n_groups
        c = self.n_components
        log_w = np.log(self.weights)
        norm_const = size * (np.log(2 * np.pi) + np.log(self.variances))
        means = self.means.reshape(c, n_groups, size)
        groups = np.empty((n, n_groups))
        joint = np.empty(n)
        step = max(1, _CHUNK_ELEMENTS // max(1, c * k))
        for s in range(0, n, step):
            xs = x[s : s + step].reshape(-1, 1, n_groups, size)
            sq = ((xs - means) ** 2).sum(axis=3)  # (rows, c, groups)
            # log N(x_g; mu_g, var I) = -size/2 log(2 pi var) - |x_g - mu_g|^2 / (2 var)
            comp = -0.5 * (norm_const[:, None] + sq / self.variances[:, None])
            groups[s : s + step] = _logsumexp(comp + log_w[:, None], axis=1)
            joint[s : s + step] = _logsumexp(comp.sum(axis=2) + log_w, axis=1)
        return groups, joint

    @classmethod
    def from_sklearn(cls, gm: GaussianMixture) -> SphericalMixture:
        return cls(
            weights=np.array(gm.weights_, dtype=np.float64),
            means=np.array(gm.means_, dtype=np.float64),
            variances=np.array(gm.covariances_, dtype=np.float64),
        )


def fit_spherical(
    x: np.ndarray,
    n_components: int,
    *,
    random_state: int | None = 0,
    reg_covar: float = 1e-6,
    n_init: int = 1,
    max_iter: int = 100,
) -> SphericalMixture:
    """Fit a spherical mixture to ``x (n, k)`` with scikit-learn's EM."""
    gm = GaussianMixture(
        n_components=n_components,
        covariance_type="spherical",
        random_state=random_state,
        reg_covar=reg_covar,
        n_init=n_init,
        max_iter=max_iter,
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ConvergenceWarning)
        gm.fit(x)
    if any(issubclass(w.category, ConvergenceWarning) for w in caught):
        log.warning("EM did not converge: %d components, %d iterations", n_components, max_iter)
    return SphericalMixture.from_sklearn(gm)


def aic(mixture: SphericalMixture, x: np.ndarray) -> float:
    """Akaike information criterion ``2*rho - 2*sum(log L)`` with the paper's ``rho``.

    (The paper's Eq. 4 writes ``ln(sum L)``; the criterion is the sum of log-likelihoods.
    scikit-learn counts one parameter fewer, a constant that never changes the choice.)
    """
    return 2.0 * mixture.n_parameters - 2.0 * float(mixture.log_density(x).sum())


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """``log(sum(exp(a)))`` along ``axis``, stable; cheaper per call than scipy's."""
    m = a.max(axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    return np.squeeze(m, axis=axis) + np.log(np.exp(a - m).sum(axis=axis))
