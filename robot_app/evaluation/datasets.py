"""Datasets the evaluation and the demo use."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from drivers.errors import FrameLogError
from drivers.framelog import FrameLogReader, write_frames
from drivers.labjson import read_lab_json
from drivers.tmf8820.frame import stack_distances, stack_histograms
from drivers.tmf8820.zones import LAB_BOARD_ROLL_DEG as LAB_ROLL_DEG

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


# -- labelled datasets: a frame log plus one label row per frame -------------------------
FRAMES_FILE = "frames.tmflog"
LABELS_FILE = "labels.jsonl"
EMPTY = "none"  # the object label of a capture of the bare surface
SPLITS = ("fit", "test")
LABEL_KEYS = ("index", "surface", "object", "distance_m", "split")


@dataclass(frozen=True)
class Dataset:
    """Labelled captures of one sensor pose over planar surfaces, with and without objects.

    ``histograms (n, 9, 128)`` raw counts, ``distances_mm (n, 9)`` on-sensor distances;
    per frame ``surface``, ``object`` (``"none"`` for the bare surface), ``distance_m``
    (to the object or the cliff; NaN when there is none), ``split`` (``"fit"``: planar
    frames reserved to fit the surface model; ``"test"``: the rest), and ``azimuth_deg``
    (the object's bearing left of the sensor's axis; NaN when unknown). ``meta``: the
    dataset's description (``kind``, ``roll_deg`` of the mount, generator settings).
    """

    histograms: np.ndarray
    distances_mm: np.ndarray
    surface: np.ndarray
    object: np.ndarray
    distance_m: np.ndarray
    split: np.ndarray
    azimuth_deg: np.ndarray
    meta: dict
    source: str

    def __len__(self) -> int:
        return int(self.histograms.shape[0])

    @property
    def kind(self) -> str:
        return str(self.meta.get("kind", "custom"))

    @property
    def roll_deg(self) -> float:
        return float(self.meta.get("roll_deg", 0.0))

    @property
    def planar(self) -> np.ndarray:
        return self.object == EMPTY

    def subset(self, mask: np.ndarray) -> Dataset:
        """The frames where ``mask (n,)`` (bool or indices) holds."""
        take = {
            k: getattr(self, k)[mask]
            for k in ("histograms", "distances_mm", "surface", "object", "distance_m")
        }
        return Dataset(
            **take,
            split=self.split[mask],
            azimuth_deg=self.azimuth_deg[mask],
            meta=self.meta,
            source=self.source,
        )


def label_row(
    index: int,
    surface: str,
    obj: str,
    distance_m: float | None,
    split: str,
    **extra,
) -> dict:
    """One row of ``labels.jsonl``; ``extra`` keys (``azimuth_deg``...) are kept."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    d = None if distance_m is None or not math.isfinite(distance_m) else round(distance_m, 4)
    return {
        "index": int(index),
        "surface": surface,
        "object": obj,
        "distance_m": d,
        "split": split,
        **extra,
    }


def save_dataset(out_dir: str | Path, frames: list, labels: list[dict], meta: dict) -> Path:
    """Write ``frames.tmflog`` (``meta`` in its header) and ``labels.jsonl`` to ``out_dir``.

    Refuses a directory that already holds a dataset (nothing is overwritten).
    """
    out = Path(out_dir)
    if len(frames) != len(labels):
        raise ValueError(f"{len(frames)} frames but {len(labels)} labels")
    for name in (FRAMES_FILE, LABELS_FILE):
        if (out / name).exists():
            raise FrameLogError(f"{out / name}: exists; not overwriting a dataset")
    out.mkdir(parents=True, exist_ok=True)
    write_frames(out / FRAMES_FILE, frames, metadata=meta)
    with open(out / LABELS_FILE, "w", encoding="utf-8") as f:
        for row in labels:
            f.write(json.dumps(row, sort_keys=True) + "\n")
    return out


def read_labels(path: str | Path) -> list[dict]:
    """The rows of a ``labels.jsonl``; a bad row is a ``FrameLogError`` naming its line."""
    path = Path(path)
    rows = []
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise FrameLogError(f"{path}: cannot read labels: {err}") from err
    for i, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as err:
            raise FrameLogError(f"{path}:{i}: not JSON: {err}") from err
        if not isinstance(row, dict):
            raise FrameLogError(f"{path}:{i}: expected an object, got {type(row).__name__}")
        missing = [k for k in LABEL_KEYS if k not in row]
        if missing:
            raise FrameLogError(f"{path}:{i}: missing {missing}")
        if row["split"] not in SPLITS:
            raise FrameLogError(f"{path}:{i}: split must be one of {SPLITS}, got {row['split']!r}")
        if row["index"] != len(rows):
            raise FrameLogError(f"{path}:{i}: index {row['index']}, expected {len(rows)}")
        rows.append(row)
    return rows


def load_dataset(path: str | Path, *, planar_m: float = 0.20, band_m: float = 0.0125) -> Dataset:
    """A dataset directory (``frames.tmflog`` + ``labels.jsonl``) or a lab JSON file.

    A lab JSON file with ``dist_to_plane`` becomes a one-surface dataset: captures within
    ``band_m`` of ``planar_m`` are planar (every other one to fit, the rest to test, as
    ``band_split``), every other capture is a deviation (the plane seen from another
    distance, the paper's definition), labelled ``plane_offset`` with its ``distance_m``
    to the plane. A file without ``dist_to_plane`` (the pyramid captures) has only
    deviation frames.
    """
    path = Path(path)
    if path.is_dir():
        return _load_dir(path)
    if path.is_file():
        return _load_lab(path, planar_m, band_m)
    raise FrameLogError(f"{path}: no such dataset (a directory with {LABELS_FILE} or a lab JSON)")


def _load_dir(path: Path) -> Dataset:
    frames_path, labels_path = path / FRAMES_FILE, path / LABELS_FILE
    for p in (frames_path, labels_path):
        if not p.is_file():
            raise FrameLogError(f"{path}: not a dataset: {p.name} is missing")
    reader = FrameLogReader(frames_path)
    frames = reader.read_all()
    rows = read_labels(labels_path)
    if len(rows) != len(frames):
        torn = " (the log has a torn tail)" if reader.torn_tail else ""
        raise FrameLogError(
            f"{path}: {len(frames)} frames{torn} but {len(rows)} label rows; they must match"
        )
    if not frames:
        raise FrameLogError(f"{path}: the dataset is empty")

    def col(key, default=np.nan):
        return np.array([np.nan if r.get(key) is None else r.get(key, default) for r in rows])

    return Dataset(
        histograms=stack_histograms(frames),
        distances_mm=stack_distances(frames),
        surface=np.array([str(r["surface"]) for r in rows]),
        object=np.array([str(r["object"]) for r in rows]),
        distance_m=col("distance_m").astype(np.float64),
        split=np.array([r["split"] for r in rows]),
        azimuth_deg=col("azimuth_deg").astype(np.float64),
        meta=dict(reader.metadata),
        source=str(path),
    )


def _load_lab(path: Path, planar_m: float, band_m: float) -> Dataset:
    caps = read_lab_json(path)
    if not caps:
        raise FrameLogError(f"{path}: no captures")
    frames = [c.frame for c in caps]
    n = len(frames)
    dist = np.array([np.nan if c.dist_to_plane_m is None else c.dist_to_plane_m for c in caps])
    obj = np.full(n, "plane_offset" if np.isfinite(dist).any() else path.stem, dtype=object)
    split = np.full(n, "test", dtype=object)
    fit_i, held_i = band_split(dist, planar_m, band_m)
    obj[fit_i] = EMPTY
    obj[held_i] = EMPTY
    split[fit_i] = "fit"
    kind = "lab_plane" if np.isfinite(dist).any() else "lab"
    meta = {
        "kind": kind,
        "roll_deg": LAB_ROLL_DEG,
        "planar_m": planar_m,
        "band_m": band_m,
        "source": str(path),
    }
    return Dataset(
        histograms=stack_histograms(frames),
        distances_mm=stack_distances(frames),
        surface=np.full(n, "white" if kind == "lab_plane" else "unknown"),
        object=obj.astype(str),
        distance_m=dist,
        split=split.astype(str),
        azimuth_deg=np.full(n, np.nan),
        meta=meta,
        source=str(path),
    )
