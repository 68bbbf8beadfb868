"""Datasets the evaluation and the demo use."""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from drivers.labjson import read_lab_json
from drivers.tmf8820.frame import stack_distances, stack_histograms

PLANE_SWEEP_FILE = "tmf8820-plane-sweep.json.gz"


@dataclass(frozen=True)
class PlaneSweep:
    """Real captures of a white plane square to the sensor at known distances.

    ``histograms (n, 9, 128)`` uint32, ``distances_mm (n, 9)`` on-sensor first-object
    distances, ``dist_to_plane_m (n,)`` ground truth.
    """

    histograms: np.ndarray
    distances_mm: np.ndarray
    dist_to_plane_m: np.ndarray
    source: str


def plane_sweep_path() -> Path:
    """The vendored copy of the shared plane sweep (MIT, see ``data/LICENSE-*``)."""
    return Path(str(resources.files("robot_app") / "data" / PLANE_SWEEP_FILE))


def load_plane_sweep(path: str | Path | None = None) -> PlaneSweep:
    """Load the plane sweep (or another lab JSON file with ``dist_to_plane``)."""
    path = Path(path) if path is not None else plane_sweep_path()
    caps = read_lab_json(path)
    frames = [c.frame for c in caps]
    dist = np.array([np.nan if c.dist_to_plane_m is None else c.dist_to_plane_m for c in caps])
    return PlaneSweep(stack_histograms(frames), stack_distances(frames), dist, str(path))


def band_split(
    dist_m: np.ndarray, centre_m: float, half_width_m: float = 0.0125
) -> tuple[np.ndarray, np.ndarray]:
    """Indices for fitting (every other capture within the band) and held-out planar ones."""
    near = np.flatnonzero(np.abs(dist_m - centre_m) <= half_width_m + 1e-9)
    return near[::2], near[1::2]
