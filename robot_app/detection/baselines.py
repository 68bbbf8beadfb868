"""The paper's two distance-only baselines, with the same interface as ``SurfaceModel``.

Both reduce a frame to one distance per zone and put those 9 numbers into the same
spherical mixture, AIC sweep and calibration as the histogram method (Sec. IV-C):

- ``DistanceModel``: the sensor's own ("proprietary") first-object distance per zone,
  input ``D (n, zones)`` in millimetres as reported (0 where the sensor found nothing).
- ``PeakModel``: the histogram peak per zone by cubic spline at 0.1-bin resolution,
  converted to metres with the range calibration; input ``H (n, zones, bins)`` raw counts.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drivers.errors import ModelError

from .checks import check_calibration_frames
from .detector import MixtureDetector
from .peaks import spline_peak_bins
from .preprocess import as_histograms, check_trim
from .ranges import bin_to_range


class DistanceModel(MixtureDetector):
    """Planar-surface model on the on-sensor distances, ``D (n, zones)`` in mm."""

    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        d = as_histograms(x, name="distances")
        if d.ndim != 2:
            raise ModelError(f"expected distances of shape (n, zones), got {d.shape}")
        if 0 in d.shape:
            raise ModelError(f"no distances: got shape {d.shape}")
        if fitting:
            self.n_zones_ = int(d.shape[1])
        elif d.shape[1] != self.n_zones_:
            raise ModelError(f"model was fitted on {self.n_zones_} zones, got {d.shape[1]}")
        return d / 1000.0


class PeakModel(MixtureDetector):
    """Planar-surface model on spline histogram peaks (metres), input ``H (n, zones, bins)``.

    ``window`` is where the peak is searched, by default the method's trim window, so both
    methods see the same range (validated into ``window_`` by ``fit``).
    """

    _param_names = ("window", *MixtureDetector._param_names)

    def __init__(
        self,
        window: tuple[int, int] = (13, 73),
        components: Iterable[int] = range(1, 16),
        target_fpr: float = 0.05,
        random_state: int | None = 0,
        **kwargs,  # selection, conformal, n_folds, reg_covar, n_init, max_iter
    ) -> None:
        super().__init__(
            components=components, target_fpr=target_fpr, random_state=random_state, **kwargs
        )
        self.window = window

    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        h = as_histograms(x)
        self._histogram_shape(h, fitting=fitting)
        if fitting:
            self.window_ = check_trim(self.window, h.shape[2])
            check_calibration_frames(h, name=type(self).__name__, trim=None)
        return bin_to_range(spline_peak_bins(h, self.window_))

    def _check_loaded(self) -> None:
        if not hasattr(self, "n_bins_") or not hasattr(self, "window_"):
            raise ModelError("the model lacks its histogram size or peak window")
        check_trim(self.window_, self.n_bins_)
