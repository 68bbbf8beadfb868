"""``SurfaceModel``: the paper's method on raw TMF8820 histograms."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drivers.errors import ModelError

from .detector import MixtureDetector
from .preprocess import NORM_RANGES, NORMS, check_trim, preprocess


class SurfaceModel(MixtureDetector):
    """A model of one sensor's view of a deviation-free plane (Sifferman et al., Sec. IV).

    Parameters
    ----------
    trim : (start, stop)
        Half-open bin window kept after pre-processing (default the paper's 13..72). It is
        also the detection range: see ``robot_app.detection.ranges.trim_for_range``.
    sigma : float
        KDE bandwidth of the ambient estimate, in counts (paper: 5).
    components : iterable of int
        Component counts tried; the one of least AIC is kept (capped by the data).
    target_fpr : float
        False-positive rate ``is_deviation`` aims for on planar frames.
    random_state : int or None
        Seed of scikit-learn's EM initialisation: a given seed gives the same model.
    ambient, normalize, norm, norm_range
        Pre-processing switches (see ``robot_app.detection.preprocess``). Use
        ``norm_range="trim"`` when the trim window must bound the detection range.
    n_folds, reg_covar, n_init, max_iter
        Calibration folds and scikit-learn ``GaussianMixture`` settings (its defaults).

    Learned attributes (after ``fit``): ``mixture_``, ``n_components_``,
    ``components_tried_``, ``aic_``, ``n_frames_``, ``n_zones_``, ``n_bins_``,
    ``calibration_log_likelihood_ (n,)``, ``calibration_zone_log_likelihood_ (n, zones)``.

    Input everywhere: ``H (n, zones, bins)`` raw counts (zones=9, bins=128 for the TMF8820).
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
        trim: tuple[int, int] = (13, 73),
        sigma: float = 5.0,
        components: Iterable[int] = range(1, 16),
        target_fpr: float = 0.05,
        random_state: int | None = 0,
        *,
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

    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        h = np.asarray(x)
        self._histogram_shape(h, fitting=fitting)
        if fitting:
            if self.norm not in NORMS:
                raise ModelError(f"norm must be one of {NORMS}, got {self.norm!r}")
            if self.norm_range not in NORM_RANGES:
                raise ModelError(
                    f"norm_range must be one of {NORM_RANGES}, got {self.norm_range!r}"
                )
            if not float(self.sigma) > 0:
                raise ModelError(f"sigma must be > 0 counts, got {self.sigma!r}")
            self.trim = check_trim(self.trim, h.shape[2])
        p = preprocess(
            h,
            sigma=float(self.sigma),
            trim=tuple(self.trim),
            ambient=bool(self.ambient),
            normalize=bool(self.normalize),
            norm=self.norm,
            norm_range=self.norm_range,
        )
        return p.reshape(p.shape[0], -1)
