"""Spherical Gaussian mixtures: scikit-learn's EM re-done in numpy, scoring with numpy.

The paper (Eq. 3) models a flattened pre-processed frame with ``c`` components, each with
a mean per bin, one variance and a weight. As the paper's code did, Eq. 3 is implemented
as scikit-learn's ``GaussianMixture(covariance_type="spherical")``: the density of a
frame is a *sum over components of a product over bins*,
``sum_c w_c prod_b N(x_b; mu_cb, var_c)``, one mixture over the whole frame; not one
mixture per bin (a product over bins of sums over components), as the formula in the
paper can be read. ``SphericalMixture`` holds exactly that and
scores it with vectorised numpy (it agrees with ``GaussianMixture.score_samples`` to
1e-9 relative; a test checks). It also gives exact marginals over groups of dimensions:
the marginal of a spherical mixture over a zone's bins is the mixture of the same weights,
the zone's slice of the means and the same variances; that tells the robot *where* a
deviation is.

``fit_spherical`` runs ``robot_app.detection.em``: scikit-learn's algorithm with the same
draws in plain numpy, the same fits (bit for bit with scikit-learn 1.9), scikit-learn
itself (``fit_spherical_sklearn``) wherever a decision is too close to call.
``MixtureStack`` scores several mixtures at once (a detector's full model and its fold
models): one matrix product for every component of every mixture.
"""

from __future__ import annotations

import functools
import itertools
import logging
import warnings
from dataclasses import dataclass

import numpy as np
import sklearn
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import ThreadpoolController

from drivers.errors import ModelError

from . import em

log = logging.getLogger(__name__)

_LOG_2PI = float(np.log(2 * np.pi))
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
        x, _ = self._check(x, 1)
        out = np.empty(x.shape[0])
        step = max(1, _CHUNK_ELEMENTS // max(1, self.n_features))
        for s in range(0, x.shape[0], step):
            out[s : s + step] = self._joint(x[s : s + step])
        return out

    def _joint(self, x: np.ndarray) -> np.ndarray:
        sq = np.einsum("ns,ns->n", x, x)[:, None] - 2.0 * (x @ self.means.T) + self._mm
        comp = self.n_features * self._half_log_norm - self._half_precision * np.maximum(sq, 0.0)
        return _logsumexp(comp + self._log_weights, axis=1)

    def group_log_density(
        self, x: np.ndarray, groups: int | tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Marginal log-densities over contiguous groups of features (the zones).

        ``groups`` is either a number of equal groups or the size of each group in order
        (per-zone trim windows keep different numbers of bins). The marginal of a spherical
        mixture over a group is the mixture of the same weights, the group's slice of the
        means and the same variances. Returns ``(per_group (n, n_groups), joint (n,))``.
        """
        if not isinstance(groups, int | np.integer):
            return self._unequal_group_log_density(x, tuple(int(g) for g in groups))
        n_groups = int(groups)
        x, size = self._check(x, n_groups)
        n = x.shape[0]
        out_groups = np.empty((n, n_groups))
        joint = np.empty(n)
        step = max(1, _CHUNK_ELEMENTS // max(1, self.n_components * self.n_features))
        for s in range(0, n, step):
            xg = x[s : s + step].reshape(-1, n_groups, size)
            # |x_g - mu_g|^2 = |x_g|^2 - 2 x_g.mu_g + |mu_g|^2, as scikit-learn expands it:
            # one batched product; the features are O(1e-2), far from cancellation.
            means, mm = self._grouped_means(n_groups)
            xm = np.matmul(means, xg.transpose(1, 2, 0))  # (groups, c, rows)
            sq = np.einsum("ngs,ngs->ng", xg, xg)[:, None, :] - 2.0 * xm.transpose(2, 1, 0)
            sq += mm
            comp = size * self._half_log_norm[:, None] - self._half_precision[:, None] * np.maximum(
                sq, 0.0
            )
            out_groups[s : s + step] = _logsumexp(comp + self._log_weights[:, None], axis=1)
            # The joint exactly as log_density computes it (not the sum over groups, which
            # differs in the last bits), so score() and log_likelihood() always agree.
            joint[s : s + step] = self._joint(x[s : s + step])
        return out_groups, joint

    def _unequal_group_log_density(
        self, x: np.ndarray, sizes: tuple[int, ...]
    ) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_features or sum(sizes) != self.n_features:
            raise ModelError(
                f"expected {self.n_features} features in groups {sizes}, got shape {x.shape}"
            )
        # All groups at once through the features' group indicator G (k, groups):
        # |x_g|^2 = x^2 G, x_g.mu_g = (x * mu_c) G, |mu_g|^2 = mu^2 G (cached); the same
        # expansion as the equal-group path, one product instead of a loop over zones.
        ind, mm, size = self._group_indicator(sizes)
        out_groups = np.empty((x.shape[0], len(sizes)))
        step = max(1, _CHUNK_ELEMENTS // max(1, self.n_components * self.n_features))
        for s in range(0, x.shape[0], step):
            xs = x[s : s + step]
            xm = np.matmul(xs[:, None, :] * self.means[None, :, :], ind)  # (rows, c, groups)
            sq = ((xs * xs) @ ind)[:, None, :] - 2.0 * xm + mm[None, :, :]
            comp = size[None, None, :] * self._half_log_norm[None, :, None] - self._half_precision[
                None, :, None
            ] * np.maximum(sq, 0.0)
            out_groups[s : s + step] = _logsumexp(comp + self._log_weights[None, :, None], axis=1)
        return out_groups, self.log_density(x)

    def _group_indicator(self, sizes: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(G (k, groups), |mu_g|^2 (c, groups), group sizes (groups,))`` for ``sizes``."""
        cached = self._group_cache.get(sizes)
        if cached is None:
            edges = np.concatenate([[0], np.cumsum(sizes)])
            ind = np.zeros((self.n_features, len(sizes)))
            for g, (a, b) in enumerate(itertools.pairwise(edges)):
                ind[a:b, g] = 1.0
            cached = (ind, (self.means * self.means) @ ind, np.asarray(sizes, dtype=np.float64))
            self._group_cache[sizes] = cached
        return cached

    def _check(self, x: np.ndarray, n_groups: int) -> tuple[np.ndarray, int]:
        x = np.asarray(x, dtype=np.float64)
        k = x.shape[1]
        if k != self.n_features:
            raise ModelError(f"expected {self.n_features} features, got {k}")
        if k % n_groups:
            raise ModelError(f"{k} features do not split into {n_groups} equal groups")
        return x, k // n_groups

    # Constants of the scoring, computed once per mixture (the dataclass is frozen; these
    # live in the instance dict).
    @functools.cached_property
    def _log_weights(self) -> np.ndarray:
        return np.log(self.weights)

    @functools.cached_property
    def _half_log_norm(self) -> np.ndarray:
        """``-0.5 log(2 pi var)`` per component: the log-normaliser per dimension."""
        return -0.5 * (_LOG_2PI + np.log(self.variances))

    @functools.cached_property
    def _half_precision(self) -> np.ndarray:
        return 0.5 / self.variances

    @functools.cached_property
    def _mm(self) -> np.ndarray:
        return np.einsum("ck,ck->c", self.means, self.means)

    def _grouped_means(self, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
        """Means as ``(groups, c, size)`` (contiguous) and their squared norms ``(c, groups)``."""
        cached = self._group_cache.get(n_groups)
        if cached is None:
            m = self.means.reshape(self.n_components, n_groups, -1)
            cached = (np.ascontiguousarray(m.transpose(1, 0, 2)), np.einsum("cgs,cgs->cg", m, m))
            self._group_cache[n_groups] = cached
        return cached

    @functools.cached_property
    def _group_cache(self) -> dict:
        return {}

    @classmethod
    def from_sklearn(cls, gm: GaussianMixture) -> SphericalMixture:
        return cls(
            weights=np.array(gm.weights_, dtype=np.float64),
            means=np.array(gm.means_, dtype=np.float64),
            variances=np.array(gm.covariances_, dtype=np.float64),
        )


class MixtureStack:
    """Several mixtures scored together: every component of every mixture in one pass.

    The means of all components are stacked (``C`` rows in all): the joint expansion
    ``|x|^2 - 2 x.mu + |mu|^2`` takes one matrix product for all of them, and the zones'
    one batched product over the zones (each zone's slice of the frame against each
    zone's slice of every mean, unequal zones padded with zeros, which add nothing).
    The log-sum-exp over each mixture's own components is one segmented reduction.
    ``scores(x)`` gives ``(zone (m, n, groups), joint (m, n))`` for the ``m`` mixtures,
    the same values as each mixture's ``group_log_density`` to rounding.
    """

    def __init__(self, mixtures: list[SphericalMixture], groups: int | tuple[int, ...]) -> None:
        if not mixtures:
            raise ModelError("no mixtures to score")
        k = mixtures[0].n_features
        if any(m.n_features != k for m in mixtures):
            raise ModelError("the mixtures have different numbers of features")
        if isinstance(groups, int | np.integer):
            if k % int(groups):
                raise ModelError(f"{k} features do not split into {int(groups)} equal groups")
            sizes = (k // int(groups),) * int(groups)
        else:
            sizes = tuple(int(g) for g in groups)
            if sum(sizes) != k:
                raise ModelError(f"expected {k} features in groups {sizes}")
        self.n_features, self.sizes = k, sizes
        counts = np.array([m.n_components for m in mixtures])
        self.n_mixtures = len(mixtures)
        self._starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        self._counts = counts
        means = np.concatenate([m.means for m in mixtures])  # (C, k)
        variances = np.concatenate([m.variances for m in mixtures])
        self._means_t = np.ascontiguousarray(means.T)  # (k, C)
        self._mm = np.einsum("ck,ck->c", means, means)
        self._log_w = np.log(np.concatenate([m.weights for m in mixtures]))
        self._half_log_norm = -0.5 * (_LOG_2PI + np.log(variances))
        self._joint_norm = k * self._half_log_norm  # (C,): the joint's log-normaliser
        self._half_precision = 0.5 / variances
        # zones: a gather of each zone's bins, padded with a zero feature (index k)
        width = max(sizes)
        edges = np.concatenate([[0], np.cumsum(sizes)])
        gather = np.full((len(sizes), width), k, dtype=np.intp)
        for g, (a, b) in enumerate(itertools.pairwise(edges)):
            gather[g, : b - a] = np.arange(a, b)
        self._gather = gather
        self._equal = len(set(sizes)) == 1
        padded = np.concatenate([means, np.zeros((means.shape[0], 1))], axis=1)
        zone_means = padded[:, gather]  # (C, groups, width)
        self._zone_means_t = np.ascontiguousarray(zone_means.transpose(1, 2, 0))  # (g, w, C)
        self._zone_mm = np.einsum("cgw,cgw->gc", zone_means, zone_means)  # (groups, C)
        sz = np.asarray(sizes, dtype=np.float64)
        self._zone_norm = sz[:, None, None] * self._half_log_norm  # (groups, 1, C)

    def scores(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(zone (m, n, groups), joint (m, n))``: each mixture's zone marginals and joint."""
        x = np.asarray(x, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise ModelError(f"expected {self.n_features} features, got shape {x.shape}")
        n = x.shape[0]
        zone = np.empty((self.n_mixtures, n, len(self.sizes)))
        joint = np.empty((self.n_mixtures, n))
        step = max(1, _CHUNK_ELEMENTS // max(1, self._means_t.shape[1] * len(self.sizes) * 8))
        for s in range(0, n, step):
            z, j = self._chunk(x[s : s + step])
            zone[:, s : s + step] = z.transpose(2, 1, 0)
            joint[:, s : s + step] = j.T
        return zone, joint

    def _chunk(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = x.shape[0]
        sq = np.einsum("ns,ns->n", x, x)[:, None] - 2.0 * (x @ self._means_t) + self._mm
        comp = self._joint_norm - self._half_precision * np.maximum(sq, 0.0)
        joint = self._segment_logsumexp(comp + self._log_w)  # (n, m)
        if self._equal:
            xg = x.reshape(n, len(self.sizes), -1).transpose(1, 0, 2)  # (groups, n, size)
        else:
            xg = np.concatenate([x, np.zeros((n, 1))], axis=1)[:, self._gather].transpose(1, 0, 2)
        xm = np.matmul(xg, self._zone_means_t)  # (groups, n, C)
        sq = np.einsum("gns,gns->gn", xg, xg)[:, :, None] - 2.0 * xm + self._zone_mm[:, None, :]
        comp = self._zone_norm - self._half_precision * np.maximum(sq, 0.0)
        zone = self._segment_logsumexp(comp + self._log_w)  # (groups, n, m)
        return zone, joint

    def _segment_logsumexp(self, a: np.ndarray) -> np.ndarray:
        """``logsumexp`` of each mixture's components along the last axis."""
        top = np.maximum.reduceat(a, self._starts, axis=-1)
        e = np.exp(a - np.repeat(top, self._counts, axis=-1))
        return top + np.log(np.add.reduceat(e, self._starts, axis=-1))


def fit_spherical(
    x: np.ndarray,
    n_components: int,
    *,
    random_state: int | None = 0,
    reg_covar: float = 1e-6,
    n_init: int = 1,
    max_iter: int = 100,
    subset: em.Subset | None = None,
) -> SphericalMixture:
    """Fit a spherical mixture to ``x (n, k)``: scikit-learn's EM, the same result.

    Runs ``robot_app.detection.em`` (the same algorithm and random draws in plain numpy,
    ~10x less time on calibration-sized data); where one of its decisions is too close
    to call, or ``random_state`` is None (a fresh draw each time), scikit-learn itself
    (``fit_spherical_sklearn``). ``subset``: ``em.Subset(x)`` when several counts are
    fitted on the same frames (what they share is then computed once).
    """
    if not np.isfinite(x).all():  # checked here: scikit-learn is told not to look
        raise ModelError(f"fit_spherical: the features hold {int((~np.isfinite(x)).sum())} "
                         "non-finite values")  # fmt: skip
    if random_state is not None and 1 <= n_components <= x.shape[0] and x.shape[0] >= 2:
        with _threadpools().limit(limits=1):
            out = em.fit(
                subset if subset is not None else em.Subset(x),
                int(n_components),
                random_state=int(random_state),
                reg_covar=float(reg_covar),
                n_init=int(n_init),
                max_iter=int(max_iter),
            )
        if out is not None:
            if not out.converged:
                log.warning(
                    "EM did not converge: %d components, %d iterations", n_components, max_iter
                )
            return SphericalMixture(out.weights, out.means, out.variances)
    return fit_spherical_sklearn(
        x,
        n_components,
        random_state=random_state,
        reg_covar=reg_covar,
        n_init=n_init,
        max_iter=max_iter,
    )


def fit_spherical_sklearn(
    x: np.ndarray,
    n_components: int,
    *,
    random_state: int | None = 0,
    reg_covar: float = 1e-6,
    n_init: int = 1,
    max_iter: int = 100,
) -> SphericalMixture:
    """Fit a spherical mixture to ``x (n, k)`` with scikit-learn's EM (the reference)."""
    gm = GaussianMixture(
        n_components=n_components,
        covariance_type="spherical",
        random_state=random_state,
        reg_covar=reg_covar,
        n_init=n_init,
        max_iter=max_iter,
    )
    if not np.isfinite(x).all():  # checked here: scikit-learn is told not to look
        raise ModelError(f"fit_spherical: the features hold {int((~np.isfinite(x)).sum())} "
                         "non-finite values")  # fmt: skip
    # A calibration fit is small (tens to hundreds of frames): k-means' OpenMP threads
    # cost more than they save (4x slower on two busy cores), so one thread. Its input
    # and parameters are checked above and by the caller: scikit-learn's own checks of
    # them were ~9% of a calibration's fitting time (the same fits, bit for bit).
    with (
        warnings.catch_warnings(record=True) as caught,
        _threadpools().limit(limits=1),
        sklearn.config_context(assume_finite=True, skip_parameter_validation=True),
    ):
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


def bic(mixture: SphericalMixture, x: np.ndarray) -> float:
    """Bayesian information criterion ``rho * ln(n) - 2*sum(log L)`` with the paper's ``rho``."""
    n = x.shape[0]
    return mixture.n_parameters * float(np.log(n)) - 2.0 * float(mixture.log_density(x).sum())


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """``log(sum(exp(a)))`` along ``axis``, stable; cheaper per call than scipy's."""
    m = a.max(axis=axis, keepdims=True)  # finite: every term is
    return np.squeeze(m, axis=axis) + np.log(np.exp(a - m).sum(axis=axis))


@functools.cache
def _threadpools() -> ThreadpoolController:
    """One controller for the process: making one scans every loaded library (about a
    millisecond in the application), and a calibration makes hundreds of fits."""
    return ThreadpoolController()
