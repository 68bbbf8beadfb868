"""``SurfaceModel``: the paper's method on raw TMF8820 histograms."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drivers.errors import ModelError

from .checks import check_calibration_frames
from .detector import MixtureDetector
from .preprocess import NORM_RANGES, NORMS, check_zone_trims, preprocess, zone_features
from .ranges import N_ZONES, trim_range_m


class SurfaceModel(MixtureDetector):
    """A model of one sensor's view of a deviation-free plane (Sifferman et al., Sec. IV).

    Parameters
    ----------
    trim : (start, stop), or one (start, stop) per zone
        Half-open bin window(s) kept after pre-processing (default the paper's 13..72 for
        every zone). It is also the detection range: ``ranges.zone_trims_for_range(range_m)``
        gives each zone the window of the one-way range ``range_m`` along its own line of
        sight (``ranges.trim_for_range`` one window for all).
    sigma : float
        KDE bandwidth of the ambient estimate, in counts (paper: 5).
    components : iterable of int
        Component counts tried (capped by the data); ``selection`` picks one.
    target_fpr : float
        The false-positive rate ``is_deviation`` holds on planar frames (see
        ``robot_app.detection.detector`` for the guarantee).
    random_state : int or None
        Seed of scikit-learn's EM initialisation: a given seed gives the same model.
    selection : "cv" (default), "bic" or "aic"
        How the component count is chosen: held-out log-likelihood over the folds, BIC,
        or the paper's AIC (see ``robot_app.detection.detector``).
    conformal : "cross" (default) or "split"
        How the p-values are calibrated (cross-conformal over ``n_folds`` contiguous folds,
        or split conformal on the second half of the frames).
    frame_statistic : "min_zone" (default) or "joint"
        What the frame-level p-value ranks: the least standardised zone log-likelihood,
        or the joint log-likelihood (see ``robot_app.detection.detector``).
    ambient, normalize, norm, norm_range
        Pre-processing switches (see ``robot_app.detection.preprocess``). Use
        ``norm_range="trim"`` when the trim window must bound the detection range.
    n_folds, reg_covar, n_init, max_iter
        Calibration folds and scikit-learn ``GaussianMixture`` settings (its defaults).

    Learned attributes (after ``fit``; the constructor's parameters are never changed):
    ``trim_`` (validated window(s)), ``mixture_`` (fitted on all frames), ``n_components_``,
    ``components_tried_``, ``criterion_``, ``aic_``, ``n_frames_``, ``n_zones_``,
    ``n_bins_``, ``fold_mixtures_``, ``fold_components_``, ``fold_zone_center_``,
    ``fold_zone_scale_ (folds, zones)``, ``calibration_fold_ (n_ref,)``,
    ``calibration_statistic_ (n_ref,)``, ``calibration_log_likelihood_ (n_ref,)``,
    ``calibration_zone_log_likelihood_ (n_ref, zones)`` (each reference frame under its
    fold's model).

    Input everywhere: ``H (n, zones, bins)`` raw counts (zones=9, bins=128 for the TMF8820).
    ``fit`` first runs ``check_calibration_frames`` over the whole histogram (``trim=None``).
    """

    _param_names = (
        "trim",
        "sigma",
        "ambient",
        "normalize",
        "norm",
        "norm_range",
        *MixtureDetector._param_names,
    )

    def __init__(
        self,
        trim: tuple[int, int] | tuple[tuple[int, int], ...] = (13, 73),
        sigma: float = 5.0,
        components: Iterable[int] = range(1, 16),
        target_fpr: float = 0.05,
        random_state: int | None = 0,
        *,
        selection: str = "cv",
        conformal: str = "cross",
        frame_statistic: str = "min_zone",
        ambient: bool = True,
        normalize: bool = True,
        norm: str = "ambient_removed",
        norm_range: str = "histogram",
        n_folds: int = 5,
        reg_covar: float = 1e-6,
        n_init: int = 1,
        max_iter: int = 100,
    ) -> None:
        super().__init__(
            components=components,
            target_fpr=target_fpr,
            random_state=random_state,
            selection=selection,
            conformal=conformal,
            frame_statistic=frame_statistic,
            n_folds=n_folds,
            reg_covar=reg_covar,
            n_init=n_init,
            max_iter=max_iter,
        )
        self.trim = trim
        self.sigma = sigma
        self.ambient = ambient
        self.normalize = normalize
        self.norm = norm
        self.norm_range = norm_range

    def _check_preprocessing(self) -> None:
        if self.norm not in NORMS:
            raise ModelError(f"norm must be one of {NORMS}, got {self.norm!r}")
        if self.norm_range not in NORM_RANGES:
            raise ModelError(f"norm_range must be one of {NORM_RANGES}, got {self.norm_range!r}")
        try:
            ok = float(self.sigma) > 0 and np.isfinite(float(self.sigma))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ModelError(f"sigma must be a finite number > 0 counts, got {self.sigma!r}")

    def _check_loaded(self) -> None:
        self._check_preprocessing()
        if not hasattr(self, "n_bins_") or not hasattr(self, "trim_"):
            raise ModelError("the model lacks its histogram size or trim window")
        if check_zone_trims(self.trim_, self.n_zones_, self.n_bins_) != self.trim_:
            raise ModelError(f"trim_ {self.trim_!r} is not a valid window")

    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        h = np.asarray(x)
        self._histogram_shape(h, fitting=fitting)
        if fitting:
            self._check_preprocessing()
            self.trim_ = check_zone_trims(self.trim, h.shape[1], h.shape[2])
            # the floor must show somewhere in the histogram, not inside the trim: a
            # forward-looking mount's top row meets the floor only beyond a short range,
            # and seeing nothing within range is that zone's clear view
            check_calibration_frames(
                h, name=type(self).__name__, trim=None, sigma=float(self.sigma)
            )
        opts = {
            "sigma": float(self.sigma),
            "ambient": bool(self.ambient),
            "normalize": bool(self.normalize),
            "norm": self.norm,
            "norm_range": self.norm_range,
        }
        if self._per_zone():
            return zone_features(h, self.trim_, **opts)
        p = preprocess(h, trim=tuple(self.trim_), **opts)
        return p.reshape(p.shape[0], -1)

    def _feature_key(self) -> tuple:
        """The class, the learned window(s) and histogram shape, and the pre-processing
        switches: everything ``_features`` reads besides the input."""
        opts = (float(self.sigma), bool(self.ambient), bool(self.normalize), self.norm)
        return (type(self), self.trim_, self.n_zones_, self.n_bins_, *opts, self.norm_range)

    def _per_zone(self) -> bool:
        return np.ndim(self.trim_[0]) > 0

    def _groups(self) -> int | tuple[int, ...]:
        if self._per_zone():
            return tuple(b - a for a, b in self.trim_)
        return self.n_zones_

    def summary(self) -> dict:
        """``MixtureDetector.summary`` plus ``trim`` (per zone when per zone), ``range_m``
        (the one-way range of each zone's last kept bin, from its own calibration) and the
        pre-processing switches."""
        out = super().summary()
        per_zone = self._per_zone()
        windows = self.trim_ if per_zone else (self.trim_,) * self.n_zones_
        out["trim"] = [list(w) for w in windows] if per_zone else list(self.trim_)
        if self.n_zones_ == N_ZONES:
            out["range_m"] = [round(trim_range_m(w, z)[1], 4) for z, w in enumerate(windows)]
        out.update(sigma=float(self.sigma), norm=self.norm, norm_range=self.norm_range)
        return out
