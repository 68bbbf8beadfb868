"""The detector's fitting and scoring as they were before the speed-up: the plain reference.

A verbatim copy of ``MixtureDetector``'s fitting (count selection, calibration folds)
and scoring, of ``SphericalMixture``'s scoring and of ``fit_spherical`` (scikit-learn's
``GaussianMixture`` for every fit, each fold model scoring on its own) as they stood at
commit 5f57d63. ``ReferenceSurfaceModel`` (and the two baselines' ``Reference*``) fit and score
that way; the identity tests (``test_identity.py``) and ``bench_detection.py`` put the
new code beside it. Not for use outside tests and benchmarks.
"""

from __future__ import annotations

import functools
import itertools
import logging
import math
import warnings
from dataclasses import dataclass

import numpy as np
import sklearn
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import ThreadpoolController

from drivers.errors import ModelError
from robot_app.detection import DistanceModel, PeakModel, SurfaceModel

log = logging.getLogger(__name__)

_LOG_2PI = float(np.log(2 * np.pi))
_CHUNK_ELEMENTS = 1 << 21
_PATIENCE = 3
_INNER_FOLDS = 3


def aic(mixture, x):
    return 2.0 * mixture.n_parameters - 2.0 * float(mixture.log_density(x).sum())


def bic(mixture, x):
    n = x.shape[0]
    return mixture.n_parameters * float(np.log(n)) - 2.0 * float(mixture.log_density(x).sum())


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """``log(sum(exp(a)))`` along ``axis``, stable; cheaper per call than scipy's."""
    m = a.max(axis=axis, keepdims=True)  # finite: every term is
    return np.squeeze(m, axis=axis) + np.log(np.exp(a - m).sum(axis=axis))


@functools.cache
def _threadpools() -> ThreadpoolController:
    return ThreadpoolController()


@dataclass(frozen=True)
class RefMixture:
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
    def from_sklearn(cls, gm: GaussianMixture) -> RefMixture:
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
) -> RefMixture:
    """Fit a spherical mixture to ``x (n, k)`` with scikit-learn's EM."""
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
    return RefMixture.from_sklearn(gm)


def _cv_train(n: int, folds: int) -> int:
    """The smallest training set of ``folds`` contiguous folds of ``n`` frames."""
    return n - math.ceil(n / max(1, min(folds, n)))


class ReferenceFitting:
    """Put first in the bases of a detector: it then fits and scores as before."""

    def fit(self, x: np.ndarray) -> ReferenceFitting:
        """Fit the surface model to frames of a deviation-free plane; returns ``self``.

        ``x``: the detector's input for ``n`` planar frames (``(n, zones, bins)`` raw
        counts for histogram models); ``n >= 4`` with the defaults, 30+ for useful
        p-values. Learned attributes of an earlier fit are cleared first.
        """
        self._check_params()
        for name in [
            k for k in vars(self) if k.endswith("_") or k in ("_reference_cache", "_scorer_cache")
        ]:
            delattr(self, name)  # a refit that fails must not leave the old model half-there
        feats = self._features(x, fitting=True)
        n = feats.shape[0]
        n_folds = min(int(self.n_folds), n)
        folds = _calibration_folds(n, n_folds, self.conformal)
        largest = n - max(len(f) for f in folds)  # the smallest training set
        if self.selection == "cv":  # the full model's folds, and those inside each fold
            largest = min(_cv_train(n, n_folds), _cv_train(largest, _INNER_FOLDS))
        if largest < 2:  # every fold model (and inner fold) is fitted on 2 or more frames
            raise ModelError(
                f"fit needs more frames: {n} frames leave {max(largest, 0)} to fit a fold "
                f"model ({self.conformal} conformal, {n_folds} folds, selection "
                f"{self.selection!r}); at least 2 are needed (4 frames with the defaults), "
                "and 30+ for useful p-values"
            )
        tried = sorted({int(c) for c in self.components if 1 <= int(c) <= largest})
        if not tried:
            raise ModelError(
                f"no component count in {list(self.components)} fits {n} frames "
                f"with {n_folds} folds (at most {max(largest, 0)})"
            )
        c, mixture, crit, aics = self._select(feats, tried)
        self.mixture_ = mixture
        self.n_components_ = c
        self.components_tried_ = np.array(tried)
        self.criterion_ = crit
        self.aic_ = aics
        self.n_frames_ = n
        if len(tried) > 1 and c == tried[-1]:
            log.warning(
                "%s chose %d components, the largest tried (%s): the criterion may not have "
                "a minimum in range; consider selection='cv' or more components",
                self.selection,
                c,
                tried,
            )
        self._calibrate(feats, folds, tried)
        n_ref = self.calibration_log_likelihood_.shape[0]
        if 1.0 / (n_ref + 1) > self.target_fpr:
            log.warning(
                "%d reference frames: the smallest p-value is 1/%d = %.3f > target_fpr %.3f, "
                "so is_deviation can never fire; collect at least %d frames",
                n_ref,
                n_ref + 1,
                1.0 / (n_ref + 1),
                self.target_fpr,
                (math.ceil(1.0 / self.target_fpr) - 1) * (n // n_ref),
            )
        return self

    def _select(
        self, feats: np.ndarray, tried: list[int], cv_folds: int | None = None
    ) -> tuple[int, RefMixture, np.ndarray, np.ndarray]:
        """Choose a count on ``feats`` by ``selection``: ``(c, mixture, criterion, aic)``.

        ``criterion`` and ``aic`` hold one value per count tried (NaN where the sweep
        stopped early); lower criterion is better. ``cv_folds``: folds of held-out
        likelihood (default ``n_folds``).
        """
        crit = np.full(len(tried), np.nan)
        aics = np.full(len(tried), np.nan)
        fits: dict[int, RefMixture] = {}
        best = 0
        for j, c in enumerate(tried):
            if self.selection == "cv":
                k = int(self.n_folds) if cv_folds is None else cv_folds
                crit[j] = -2.0 * self._held_out_log_likelihood(feats, c, k)
            else:
                fits[c] = self._fit_mixture(feats, c)
                aics[j] = aic(fits[c], feats)
                crit[j] = aics[j] if self.selection == "aic" else bic(fits[c], feats)
            if crit[j] < crit[best]:  # ties: the first, i.e. the fewest components
                best = j
            if self.selection != "aic" and j - best >= _PATIENCE:
                break
        c = tried[best]
        mixture = fits.get(c) or self._fit_mixture(feats, c)
        if self.selection == "cv":
            aics[best] = aic(mixture, feats)
        return c, mixture, crit, aics

    def _held_out_log_likelihood(self, feats: np.ndarray, c: int, folds: int) -> float:
        n = feats.shape[0]
        total = 0.0
        for held in np.array_split(np.arange(n), min(folds, n)):
            train = np.setdiff1d(np.arange(n), held)
            total += float(self._fit_mixture(feats[train], c).log_density(feats[held]).sum())
        return total

    def _calibrate(self, feats: np.ndarray, folds: list[np.ndarray], tried: list[int]) -> None:
        """Fold models (each selected and fitted without its fold) and their references."""
        n = feats.shape[0]
        models, comps, fold_of = [], [], np.full(n, -1, dtype=np.int64)
        joint, zone, stat, centers, scales = [], [], [], [], []
        groups = self._groups()
        for k, held in enumerate(folds):
            train = np.setdiff1d(np.arange(n), held)
            cap = len(train)
            if self.selection == "cv":
                cap = _cv_train(cap, _INNER_FOLDS)
            c, m, _, _ = self._select(
                feats[train], [t for t in tried if t <= cap], cv_folds=_INNER_FOLDS
            )
            models.append(m)
            comps.append(c)
            fold_of[held] = k
            # The zones' scale, from the fold model's own training frames only (so the
            # statistic stays a function of the model: the conformal argument holds).
            zt, _ = m.group_log_density(feats[train], groups)
            center, scale = zt.mean(axis=0), zt.std(axis=0)
            scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
            centers.append(center)
            scales.append(scale)
            z, j = m.group_log_density(feats[held], groups)
            zone.append(z)
            joint.append(j)
            stat.append(self._frame_stat(z, j, center, scale))
        order = np.concatenate(folds)
        self.fold_mixtures_ = models
        self.fold_components_ = np.array(comps, dtype=np.int64)
        self.fold_zone_center_ = np.array(centers)
        self.fold_zone_scale_ = np.array(scales)
        self.calibration_fold_ = fold_of[order]
        self.calibration_log_likelihood_ = np.concatenate(joint)
        self.calibration_zone_log_likelihood_ = np.concatenate(zone, axis=0)
        self.calibration_statistic_ = np.concatenate(stat)

    def _frame_stat(
        self, zone: np.ndarray, joint: np.ndarray, center: np.ndarray, scale: np.ndarray
    ) -> np.ndarray:
        """The frame statistic (larger = more planar): see ``frame_statistic``."""
        if self.frame_statistic == "joint":
            return joint
        return ((zone - center) / scale).min(axis=1)

    def _fit_mixture(self, feats: np.ndarray, c: int) -> RefMixture:
        return fit_spherical(
            feats,
            c,
            random_state=self.random_state,
            reg_covar=self.reg_covar,
            n_init=self.n_init,
            max_iter=self.max_iter,
        )

    def _scores(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        return self.mixture_.group_log_density(self._features(x, fitting=False), self._groups())

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """Log-likelihood of each frame under the surface model (all frames), ``(n,)``."""
        self._check_fitted()
        return self.mixture_.log_density(self._features(x, fitting=False))

    def zone_log_likelihood(self, x):
        return self._scores(x)[0]

    def score(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Everything the runner needs for a batch, in one pass over the features.

        Returns a dict of arrays:

        - ``log_likelihood (n,)``, ``zone_log_likelihood (n, zones)``: under the model
          fitted on all calibration frames (``mixture_``);
        - ``p_value (n,)``: the frame-level conformal p-value (the frame statistic under
          every fold model, ranked among that fold's reference frames);
          ``deviation_probability = 1 - p_value``; ``is_deviation = p_value <=
          target_fpr``, whose false-positive rate on planar frames the module docstring
          bounds;
        - ``zone_p_value (n, zones)``, ``zone_deviation_probability = 1 - zone_p_value``:
          the same per zone, each valid for its zone alone (for steering).
        """
        self._check_fitted()
        feats = self._features(x, fitting=False)
        groups = self._groups()
        zone, joint = self.mixture_.group_log_density(feats, groups)
        count = np.zeros(joint.shape[0])
        zone_count = np.zeros(zone.shape)
        for k, (ref, zone_ref) in enumerate(self._references()):
            zk, jk = self.fold_mixtures_[k].group_log_density(feats, groups)
            tk = self._frame_stat(zk, jk, self.fold_zone_center_[k], self.fold_zone_scale_[k])
            count += np.searchsorted(ref, tk, side="right")
            zone_count += _count_at_most(zone_ref, zk)
        n_ref = self.calibration_log_likelihood_.shape[0]
        p = (1.0 + count) / (n_ref + 1.0)
        zone_p = (1.0 + zone_count) / (n_ref + 1.0)
        return {
            "log_likelihood": joint,
            "zone_log_likelihood": zone,
            "p_value": p,
            "zone_p_value": zone_p,
            "deviation_probability": 1.0 - p,
            "is_deviation": p <= self.target_fpr,
            "zone_deviation_probability": 1.0 - zone_p,
        }

    def _references(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per fold: its frames' sorted frame statistics and per-zone (column-sorted) scores."""
        cached = self.__dict__.get("_reference_cache")
        if cached is None or cached[0] is not self.calibration_statistic_:
            fold = self.calibration_fold_
            refs = [
                (
                    np.sort(self.calibration_statistic_[fold == k]),
                    np.sort(self.calibration_zone_log_likelihood_[fold == k], axis=0),
                )
                for k in range(len(self.fold_mixtures_))
            ]
            cached = (self.calibration_statistic_, refs)
            self._reference_cache = cached
        return cached[1]


class ReferenceSurfaceModel(ReferenceFitting, SurfaceModel):
    """``SurfaceModel`` fitted and scored by the code before the speed-up."""


class ReferencePeakModel(ReferenceFitting, PeakModel):
    """``PeakModel`` fitted and scored by the code before the speed-up."""


class ReferenceDistanceModel(ReferenceFitting, DistanceModel):
    """``DistanceModel`` fitted and scored by the code before the speed-up."""


def _calibration_folds(n: int, n_folds: int, conformal: str) -> list[np.ndarray]:
    """Contiguous reference blocks: ``n_folds`` of them (cross), or the second half (split)."""
    if conformal == "split":
        return [np.arange(n // 2, n)]
    return np.array_split(np.arange(n), n_folds)


def _count_at_most(ref_sorted: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Per column, how many of ``ref_sorted (m, z)`` are <= each of ``scores (n, z)``
    (what ``searchsorted(side="right")`` counts): one comparison for small batches (one
    frame on the robot), a search per column for large ones."""
    n, z = scores.shape
    if n * ref_sorted.shape[0] * z <= 1 << 20:
        return (ref_sorted[None, :, :] <= scores[:, None, :]).sum(axis=1)
    return np.stack(
        [np.searchsorted(ref_sorted[:, j], scores[:, j], side="right") for j in range(z)], axis=1
    )
