"""One detector per sensor: fit it on calibration frames, turn each frame into a Detection.

The detector is the paper's histogram model (``SurfaceModel``) or one of its two
distance-only baselines fed by the same frames (``PeakModel`` on the histograms,
``DistanceModel`` on the on-sensor distances), so the same policy can be compared on all
three. The detection range (``range_m``, one-way along each zone's line of sight) becomes
the bin trim with ``norm_range="trim"``: nothing beyond it can change what the model sees.
For the on-sensor distances the same range is applied by clipping: a distance beyond the
range, or no object at all (0 mm), reads as the range itself.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.errors import ModelError
from drivers.tmf8820.frame import Frame, stack_distances, stack_histograms
from robot_app import detection as det
from robot_app.config import DetectorConfig
from robot_app.detection.locate import FloorTemplate, locate
from robot_app.records import Detection

log = logging.getLogger(__name__)

MODEL_CLASSES = {
    "histogram": det.SurfaceModel,
    "peaks": det.PeakModel,
    "distances": det.DistanceModel,
}


def build_model(kind: str, cfg: DetectorConfig, range_m: float):
    """An unfitted model of ``kind`` for a detection range."""
    common = dict(
        components=range(cfg.components[0], cfg.components[1] + 1),
        target_fpr=cfg.target_fpr,
        random_state=cfg.random_state,
    )
    if kind == "histogram":
        return det.SurfaceModel(
            trim=det.zone_trims_for_range(range_m), sigma=cfg.sigma, norm_range="trim", **common
        )
    if kind == "peaks":
        return det.PeakModel(window=det.trim_for_range(range_m), **common)
    if kind == "distances":
        return det.DistanceModel(**common)
    raise ModelError(f"unknown detector kind {kind!r}; expected one of {sorted(MODEL_CLASSES)}")


def model_input(kind: str, frames: list[Frame] | Frame, range_m: float) -> np.ndarray:
    """What the model of ``kind`` reads from frames: ``(n, 9, 128)`` counts or ``(n, 9)``
    clipped distances in mm."""
    fs = [frames] if isinstance(frames, Frame) else list(frames)
    if kind == "distances":
        d = stack_distances(fs).astype(np.float64)
        cap = 1000.0 * range_m
        return np.where((d <= 0) | (d > cap), cap, d)
    return stack_histograms(fs)


def model_hash(model) -> str:
    """The first 16 hex digits of the model's fingerprint (its file's SHA-256)."""
    return model.fingerprint()[:16]


@dataclass
class SensorDetector:
    """A fitted model for one sensor and the range it was built for."""

    sensor: str
    kind: str
    range_m: float
    model: object
    hash: str = ""
    # the calibration frames' floor template for locating deviations (computed at fit,
    # not stored in the model file: a loaded detector has none and locates nothing)
    template: FloorTemplate | None = None

    def __post_init__(self) -> None:
        if not self.hash:
            self.hash = model_hash(self.model)

    @classmethod
    def fit(
        cls, sensor: str, kind: str, cfg: DetectorConfig, range_m: float, frames: list[Frame]
    ) -> SensorDetector:
        """Check the calibration frames, fit, and return the detector.

        Raises ``ModelError`` naming the sensor when the frames cannot make a model.
        """
        if not frames:
            raise ModelError(f"sensor {sensor!r}: no calibration frames")
        x = model_input(kind, frames, range_m)
        model = build_model(kind, cfg, range_m)
        if kind == "histogram":
            # over all bins, not the trim: a forward-looking mount's top row sees the
            # floor only beyond a short range, and "nothing within range" is its clear view
            det.check_calibration_frames(x, name=sensor, trim=None, sigma=cfg.sigma)
        try:
            model.fit(x)
        except ModelError as err:
            raise ModelError(f"sensor {sensor!r}: cannot fit a {kind} model: {err}") from err
        template = None
        if len(frames) >= 2:
            template = FloorTemplate.fit(
                stack_histograms(frames), det.zone_trims_for_range(range_m), sigma=cfg.sigma
            )
        return cls(sensor, kind, range_m, model, template=template)

    @property
    def locates(self) -> bool:
        """Whether its deviations are located (it has a floor template)."""
        return self.template is not None

    def detect(self, frame: Frame, seq: int, *, locating: bool = True) -> Detection:
        """The frame scored; a deviating one also located (``locating``: a caller that
        picks among several detectors locates only the one it keeps, ``located_in``)."""
        s = self.model.score(model_input(self.kind, frame, self.range_m))
        return self.detection(frame, seq, s, locating=locating)

    def detection(self, frame: Frame, seq: int, s: dict, *, locating: bool = True) -> Detection:
        """The Detection of ``frame`` from its ``score`` dict ``s`` (one row), made by this
        detector's model (``detect``, or several floors scored together: ``floor_union``)."""
        deviating = bool(s["is_deviation"][0])
        # located only in a deviating frame (what the policy reads; it costs about as
        # much as scoring)
        located = self.located_in(frame) if deviating and locating else ()
        return Detection(
            sensor=self.sensor,
            t_s=float(frame.t_s),
            seq=seq,
            probability=float(s["deviation_probability"][0]),
            is_deviation=bool(s["is_deviation"][0]),
            zone_probability=s["zone_deviation_probability"][0],
            log_likelihood=float(s["log_likelihood"][0]),
            zone_log_likelihood=s["zone_log_likelihood"][0],
            model_hash=self.hash,
            range_m=self.range_m,
            log_p_value=float(s["log_p_value"][0]),
            located=located,
        )

    def located_in(self, frame: Frame) -> tuple:
        """Where the frame departs from the calibration floor (none without a template)."""
        if self.template is None:
            return ()
        return tuple(locate(frame.histograms, self.template))

    def summary(self) -> dict:
        m = self.model
        return {**m.summary(), "kind": self.kind, "range_m": self.range_m, "hash": self.hash}

    def save(self, directory: Path) -> Path:
        path = Path(directory) / f"{self.sensor}.npz"
        self.model.save(path)
        return path

    @classmethod
    def load(cls, sensor: str, kind: str, range_m: float, path: Path) -> SensorDetector:
        model = MODEL_CLASSES[kind].load(path)
        return cls(sensor, kind, range_m, model)
