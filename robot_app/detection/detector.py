"""What every planar-surface detector shares: the AIC sweep, calibration and scoring.

A detector turns its input into a feature matrix ``(n, k)`` whose columns split into equal
groups, one per zone (``_features``); everything else is common:

- ``fit``: a spherical mixture for every component count in ``components`` (capped so that
  every cross-validation fold can fit it), keep the one of least AIC, then refit it on
  ``n_folds`` contiguous folds to get *out-of-fold* log-likelihoods of the calibration
  frames. Those are the reference distribution of "planar" scores. Contiguous folds (not
  shuffled) because calibration frames come from one drive: neighbours look alike, and a
  shuffled split would make new ground look more familiar than it is.
- The planar p-value of a frame is its rank among the reference scores,
  ``(1 + #{ref <= ll}) / (n + 1)``; ``deviation_probability = 1 - p``. ``is_deviation`` is
  ``p <= target_fpr``, which keeps the false-positive rate on planar frames at or below
  ``target_fpr`` when they resemble the calibration frames (a conformal test).
  The smallest possible p-value is ``1 / (n + 1)``: with fewer than ``1/target_fpr - 1``
  calibration frames ``is_deviation`` can never fire, and ``fit`` warns.
- The same holds per zone, from the exact marginal of the mixture over the zone.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

import numpy as np

from drivers.errors import ModelError

from .mixture import SphericalMixture, aic, fit_spherical
from .persistence import load_detector, save_detector

log = logging.getLogger(__name__)


class MixtureDetector:
    """Base class: subclasses define ``_features``, ``_param_names`` and input checks."""

    _param_names: tuple[str, ...] = (
        "components",
        "target_fpr",
        "random_state",
        "n_folds",
        "reg_covar",
        "n_init",
        "max_iter",
    )

    def __init__(
        self,
        *,
        components: Iterable[int] = range(1, 16),
        target_fpr: float = 0.05,
        random_state: int | None = 0,
        n_folds: int = 5,
        reg_covar: float = 1e-6,
        n_init: int = 1,
        max_iter: int = 100,
    ) -> None:
        self.components = components
        self.target_fpr = target_fpr
        self.random_state = random_state
        self.n_folds = n_folds
        self.reg_covar = reg_covar
        self.n_init = n_init
        self.max_iter = max_iter

    # -- subclass hooks -------------------------------------------------------------
    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        """Input -> feature matrix ``(n, n_zones_ * per_zone)``; validates the input."""
        raise NotImplementedError

    def _histogram_shape(self, h: np.ndarray, *, fitting: bool) -> None:
        """Check ``h (n, zones, bins)``; remember the shape when fitting, else compare."""
        if h.ndim != 3:
            hint = " (one frame? pass H[None])" if h.ndim == 2 else ""
            raise ModelError(f"expected histograms of shape (n, zones, bins), got {h.shape}{hint}")
        if fitting:
            self.n_zones_, self.n_bins_ = int(h.shape[1]), int(h.shape[2])
        elif h.shape[1:] != (self.n_zones_, self.n_bins_):
            raise ModelError(
                f"model was fitted on (n, {self.n_zones_}, {self.n_bins_}) histograms, "
                f"got {h.shape}"
            )

    # -- fitting -------------------------------------------------------------------
    def fit(self, x: np.ndarray) -> MixtureDetector:
        """Fit the surface model to frames of a deviation-free plane; returns ``self``."""
        self._check_params()
        feats = self._features(x, fitting=True)
        n = feats.shape[0]
        if n < 2:
            raise ModelError(f"fit needs at least 2 frames, got {n}")
        n_folds = min(int(self.n_folds), n)
        largest = n - math.ceil(n / n_folds)  # smallest training fold
        tried = sorted({int(c) for c in self.components if 1 <= int(c) <= largest})
        if not tried:
            raise ModelError(
                f"no component count in {list(self.components)} fits {n} frames "
                f"with {n_folds} folds (at most {largest})"
            )
        fits = [self._fit_mixture(feats, c) for c in tried]
        scores = np.array([aic(m, feats) for m in fits])
        best = int(np.argmin(scores))  # ties: the first, i.e. the fewest components
        self.mixture_ = fits[best]
        self.n_components_ = tried[best]
        self.components_tried_ = np.array(tried)
        self.aic_ = scores
        self.n_frames_ = n
        oof_zone, oof = self._out_of_fold(feats, self.n_components_, n_folds)
        self.calibration_log_likelihood_ = np.sort(oof)
        self.calibration_zone_log_likelihood_ = np.sort(oof_zone, axis=0)
        if 1.0 / (n + 1) > self.target_fpr:
            log.warning(
                "%d calibration frames: the smallest p-value is 1/%d = %.3f > target_fpr %.3f, "
                "so is_deviation can never fire; collect at least %d frames",
                n,
                n + 1,
                1.0 / (n + 1),
                self.target_fpr,
                math.ceil(1.0 / self.target_fpr) - 1,
            )
        return self

    def _fit_mixture(self, feats: np.ndarray, c: int) -> SphericalMixture:
        return fit_spherical(
            feats,
            c,
            random_state=self.random_state,
            reg_covar=self.reg_covar,
            n_init=self.n_init,
            max_iter=self.max_iter,
        )

    def _out_of_fold(
        self, feats: np.ndarray, c: int, n_folds: int
    ) -> tuple[np.ndarray, np.ndarray]:
        n = feats.shape[0]
        zone = np.empty((n, self.n_zones_))
        joint = np.empty(n)
        for held in np.array_split(np.arange(n), n_folds):
            train = np.setdiff1d(np.arange(n), held)
            m = self._fit_mixture(feats[train], c)
            zone[held], joint[held] = m.group_log_density(feats[held], self.n_zones_)
        return zone, joint

    def _check_params(self) -> None:
        if not 0.0 < float(self.target_fpr) < 1.0:
            raise ModelError(f"target_fpr must be in (0, 1), got {self.target_fpr!r}")
        if int(self.n_folds) < 2:
            raise ModelError(f"n_folds must be at least 2, got {self.n_folds!r}")
        if not float(self.reg_covar) >= 0.0:
            raise ModelError(f"reg_covar must be >= 0, got {self.reg_covar!r}")

    # -- scoring -------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "mixture_"):
            name = type(self).__name__
            raise ModelError(f"this {name} is not fitted yet: call fit(...) or {name}.load(path)")

    def _scores(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self._check_fitted()
        return self.mixture_.group_log_density(self._features(x, fitting=False), self.n_zones_)

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """Log-likelihood of each frame under the surface model, ``(n,)``."""
        self._check_fitted()
        return self.mixture_.log_density(self._features(x, fitting=False))

    def zone_log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """Log-likelihood of each zone's part of each frame (exact marginal), ``(n, zones)``."""
        return self._scores(x)[0]

    def planar_p_value(self, x: np.ndarray) -> np.ndarray:
        """Rank of each frame's log-likelihood among the calibration frames', ``(n,)``."""
        self._check_fitted()
        return _p_value(self.calibration_log_likelihood_, self.log_likelihood(x))

    def deviation_probability(self, x: np.ndarray) -> np.ndarray:
        """``1 - planar p-value`` of each frame, in [0, 1], ``(n,)``."""
        return 1.0 - self.planar_p_value(x)

    def is_deviation(self, x: np.ndarray) -> np.ndarray:
        """Whether each frame's planar p-value is at most ``target_fpr``, ``(n,)`` bool."""
        return self.planar_p_value(x) <= self.target_fpr

    def zone_deviation_probability(self, x: np.ndarray) -> np.ndarray:
        """Per-zone ``1 - p-value`` against the zones' calibration scores, ``(n, zones)``."""
        self._check_fitted()
        return 1.0 - self._zone_p_values(self.zone_log_likelihood(x))

    def score(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Everything the runner needs for a batch in one pass over the features."""
        zone, joint = self._scores(x)
        p = _p_value(self.calibration_log_likelihood_, joint)
        zone_p = self._zone_p_values(zone)
        return {
            "log_likelihood": joint,
            "zone_log_likelihood": zone,
            "deviation_probability": 1.0 - p,
            "is_deviation": p <= self.target_fpr,
            "zone_deviation_probability": 1.0 - zone_p,
        }

    def _zone_p_values(self, zone: np.ndarray) -> np.ndarray:
        """Each zone's score ranked among that zone's calibration scores, ``(n, zones)``."""
        ref = self.calibration_zone_log_likelihood_
        return np.stack([_p_value(ref[:, z], zone[:, z]) for z in range(ref.shape[1])], axis=1)

    # -- persistence ---------------------------------------------------------------
    def get_params(self) -> dict:
        out = {}
        for name in self._param_names:
            v = getattr(self, name)
            out[name] = list(v) if isinstance(v, range | tuple | list) else v
        return out

    def save(self, path) -> None:
        """Write the fitted model to ``path`` (``.npz`` arrays + JSON metadata, no pickle)."""
        self._check_fitted()
        save_detector(self, path)

    @classmethod
    def load(cls, path):
        """Read a model written by ``save``; refuses other classes, versions or damage."""
        return load_detector(path, cls)


def _p_value(reference_sorted: np.ndarray, scores: np.ndarray) -> np.ndarray:
    n = reference_sorted.shape[0]
    rank = np.searchsorted(reference_sorted, scores, side="right")
    return (1.0 + rank) / (n + 1.0)
