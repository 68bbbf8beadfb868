"""The paper's detection method: pre-processing, the surface model, baselines, range<->bins.

Pure computation: imports numpy, scipy and scikit-learn, and ``drivers.errors`` for the
exception tree; no I/O module, no clock. See ``SurfaceModel`` for the entry point.
"""

from .ambient import ambient_level
from .baselines import DistanceModel, PeakModel
from .checks import check_calibration_frames
from .detector import MixtureDetector
from .mixture import SphericalMixture
from .peaks import spline_peak_bins
from .preprocess import preprocess
from .ranges import (
    bin_to_range,
    range_to_bin,
    trim_for_range,
    trim_range_m,
    zone_trims_for_range,
)
from .surface_model import SurfaceModel

__all__ = [
    "DistanceModel",
    "MixtureDetector",
    "PeakModel",
    "SphericalMixture",
    "SurfaceModel",
    "ambient_level",
    "bin_to_range",
    "check_calibration_frames",
    "preprocess",
    "range_to_bin",
    "spline_peak_bins",
    "trim_for_range",
    "trim_range_m",
    "zone_trims_for_range",
]
