"""Emulated vs real histograms of posed captures of a known mesh (the lab's pyramid).

``../shared/data/lcspc-pyramid/`` (MIT, ``uwgraphics/LCSPCData``): 256 real TMF8820
captures of a pyramid on a table from known arm poses, and the ground-truth mesh. Per
capture and zone this compares one emulated frame at the capture's pose with the real
one: the peak error (spline peaks, bins), the shape L1 (ambient removed, L1-normalised),
the count ratio (ambient-removed totals, emulated / real) and whether two returns are
seen in each.

The dataset's sensor frame: the sensor looks along its own +z; looking out, +y is up
and +x is to the left. The emulator's: x forward, y left, z up; so the emulator's axes
are the pose's (z, x, y) columns, then the package's roll about the optical axis.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import find_peaks

from drivers.errors import ConfigError
from drivers.labjson import read_lab_json
from drivers.tmf8820.zones import LAB_BOARD_ROLL_DEG
from robot_app.detection import ambient_level
from robot_app.detection.peaks import spline_peak_bins
from sim.emulator import Pose, TMF8820Emulator, rotation_ypr
from sim.geometry import Scene
from sim.optics import Optics

PYRAMID_FILES = ("pyramid.json", "pyramid_random.json")
MESH_FILE = "pyramid2.stl"
PEAK_WINDOW = (13, 100)
HOLD_OUT_EVERY = 4  # every 4th capture of each file is held out of any fit


@dataclass(frozen=True)
class PosedCaptures:
    """``histograms (n, 9, 128)``, ``poses (n, 4, 4)`` (sensor to world), the on-sensor
    results ``distances_mm``/``confidences``/``distances2_mm``/``confidences2`` ``(n, 9)``,
    ``source (n,)`` index into ``files``, ``held_out (n,)`` bool, and the mesh triangles
    ``(m, 3, 3)`` in world metres."""

    histograms: np.ndarray
    poses: np.ndarray
    distances_mm: np.ndarray
    confidences: np.ndarray
    distances2_mm: np.ndarray
    confidences2: np.ndarray
    source: np.ndarray
    held_out: np.ndarray
    triangles: np.ndarray
    files: tuple[str, ...]


def shared_data_dir() -> Path:
    """``../shared/data`` beside the repository (CI has it there), or the directory
    ``$ROBOT_APP_SHARED/data`` when that variable is set (a clone elsewhere)."""
    root = os.environ.get("ROBOT_APP_SHARED")
    if root:
        return Path(root) / "data"
    return Path(__file__).resolve().parents[2] / "../shared/data"


def read_binary_stl(path: Path) -> np.ndarray:
    """Triangles ``(m, 3, 3)`` float64 of a binary STL file."""
    raw = path.read_bytes()
    if len(raw) < 84:
        raise ConfigError(f"{path}: too short for a binary STL")
    (n,) = struct.unpack_from("<I", raw, 80)
    if len(raw) != 84 + 50 * n:
        raise ConfigError(f"{path}: {n} triangles need {84 + 50 * n} bytes, got {len(raw)}")
    rec = np.frombuffer(
        raw,
        dtype=np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")]),
        count=n,
        offset=84,
    )
    return rec["v"].astype(np.float64)


def load_pyramid(directory: Path | None = None) -> PosedCaptures:
    directory = Path(directory) if directory is not None else shared_data_dir() / "lcspc-pyramid"
    if not directory.is_dir():
        raise ConfigError(f"{directory}: no pyramid captures there")
    frames, poses, source, held = [], [], [], []
    for k, name in enumerate(PYRAMID_FILES):
        caps = read_lab_json(directory / name)
        for i, c in enumerate(caps):
            if c.pose is None:
                raise ConfigError(f"{directory / name}: capture {i} has no pose")
            frames.append(c.frame)
            poses.append(c.pose)
            source.append(k)
            held.append(i % HOLD_OUT_EVERY == HOLD_OUT_EVERY - 1)
    stack = lambda key: np.stack([getattr(f, key) for f in frames])  # noqa: E731
    return PosedCaptures(
        histograms=stack("histograms"),
        poses=np.stack(poses),
        distances_mm=stack("distances_mm"),
        confidences=stack("confidences"),
        distances2_mm=stack("distances2_mm"),
        confidences2=stack("confidences2"),
        source=np.array(source),
        held_out=np.array(held),
        triangles=read_binary_stl(directory / MESH_FILE),
        files=PYRAMID_FILES,
    )


@dataclass(frozen=True, eq=False)
class Setup:
    """How a capture set's recorded poses miss the truth, fixed for the whole set (a
    hand-eye calibration): the sensor's offset ``sensor_offset_m (3,)`` and small
    rotation ``sensor_rotvec_rad (3,)`` in the dataset's sensor frame, and the mesh's
    offset ``mesh_offset_m (3,)`` in the world. Zero: the poses as recorded."""

    sensor_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mesh_offset_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sensor_rotvec_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def apply(self, poses: np.ndarray) -> np.ndarray:
        """Corrected poses ``(n, 4, 4)``."""
        from scipy.spatial.transform import Rotation

        out = np.array(poses, dtype=np.float64, copy=True)
        rot = Rotation.from_rotvec(np.asarray(self.sensor_rotvec_rad, float)).as_matrix()
        out[:, :3, :3] = poses[:, :3, :3] @ rot
        out[:, :3, 3] += poses[:, :3, :3] @ np.asarray(self.sensor_offset_m, float)
        out[:, :3, 3] -= np.asarray(self.mesh_offset_m, float)
        return out

    def vector(self) -> np.ndarray:
        return np.r_[self.sensor_offset_m, self.mesh_offset_m, self.sensor_rotvec_rad]

    @classmethod
    def from_vector(cls, x: np.ndarray) -> Setup:
        x = np.asarray(x, dtype=np.float64)
        return cls(x[0:3].copy(), x[3:6].copy(), x[6:9].copy())


def subset(caps: PosedCaptures, mask: np.ndarray) -> PosedCaptures:
    """The captures ``mask`` (same mesh and files)."""
    keep = ("triangles", "files")
    return PosedCaptures(
        **{
            k: getattr(caps, k) if k in keep else getattr(caps, k)[mask]
            for k in caps.__dataclass_fields__
        }
    )


def sensor_pose(pose: np.ndarray, roll_deg: float) -> Pose:
    """The emulator's pose for a dataset pose (4 x 4, sensor to world) and package roll."""
    axes = pose[:3, [2, 0, 1]]  # forward, left, up
    return Pose(pose[:3, 3].copy(), axes @ rotation_ypr(0.0, 0.0, np.radians(roll_deg)))


def pyramid_scene(triangles: np.ndarray, material: str = "white") -> Scene:
    """The mesh as one scene of one material (the table's albedo is not known: it folds
    into the unit's gain, which is fitted per unit)."""
    scene = Scene()
    scene.meshes.append((triangles, scene.material_index(material)))
    return scene


def emulate(
    caps: PosedCaptures, emulator: TMF8820Emulator, roll_deg: float, setup: Setup | None = None
) -> np.ndarray:
    """One emulated frame per capture, ``(n, 9, 128)`` float64."""
    recorded = caps.poses if setup is None else setup.apply(caps.poses)
    poses = [sensor_pose(p, roll_deg) for p in recorded]
    out = []
    for lo in range(0, len(poses), 32):
        frames = emulator.render(poses[lo : lo + 32], names=["s"] * len(poses[lo : lo + 32]))
        out += [f.histograms for f in frames]
    return np.stack(out).astype(np.float64)


def compare_all(
    caps: PosedCaptures,
    optics: Optics | None = None,
    setup: Setup | None = None,
    *,
    roll_deg: float = LAB_BOARD_ROLL_DEG,
    seed: int = 0,
    rays_per_zone: int = 256,
) -> dict[str, np.ndarray]:
    """``compare`` of every capture against one emulated frame at its pose."""
    emu = TMF8820Emulator(
        pyramid_scene(caps.triangles), seed=seed, optics=optics, rays_per_zone=rays_per_zone
    )
    return compare(caps.histograms, emulate(caps, emu, roll_deg, setup))


def returns(h: np.ndarray) -> np.ndarray:
    """Number of returns per histogram ``(..., 128)`` -> ``(...,)``: peaks of the
    ambient-removed counts in the peak window with a prominence of at least 4% of the
    strongest and 8 Poisson sigmas of the ambient (the same rule for real and emulated)."""
    lead = h.shape[:-1]
    rows = h.reshape(-1, h.shape[-1]).astype(np.float64)
    amb = ambient_level(rows)
    out = np.zeros(rows.shape[0], dtype=np.int64)
    lo, hi = PEAK_WINDOW
    for i, (row, a) in enumerate(zip(rows, amb, strict=True)):
        sig = row[lo:hi] - a
        thr = max(0.04 * sig.max(), 8.0 * np.sqrt(max(a, 1.0)))
        peaks, _ = find_peaks(np.r_[0.0, sig, 0.0], prominence=thr, distance=3)
        out[i] = peaks.size
    return out.reshape(lead)


def compare(real: np.ndarray, emu: np.ndarray) -> dict[str, np.ndarray]:
    """Per capture and zone ``(n, 9)``: ``peak_err_bins``, ``l1``, ``count_ratio``,
    ``two_real``, ``two_emu``."""
    real, emu = real.astype(np.float64), emu.astype(np.float64)
    rr = real - ambient_level(real)[..., None]
    ee = emu - ambient_level(emu)[..., None]
    lo, hi = PEAK_WINDOW
    rr_w, ee_w = rr[..., lo:hi], ee[..., lo:hi]
    l1 = np.abs(
        rr_w / np.abs(rr_w).sum(-1, keepdims=True) - ee_w / np.abs(ee_w).sum(-1, keepdims=True)
    ).sum(-1)
    return {
        "peak_err_bins": np.abs(
            spline_peak_bins(real, PEAK_WINDOW) - spline_peak_bins(emu, PEAK_WINDOW)
        ),
        "l1": l1,
        "count_ratio": ee_w.sum(-1) / np.maximum(rr_w.sum(-1), 1.0),
        "two_real": returns(real) >= 2,
        "two_emu": returns(emu) >= 2,
    }


def summary(c: dict[str, np.ndarray], mask: np.ndarray | None = None) -> dict[str, float]:
    """The figures the targets are stated in, over captures ``mask`` (all by default)."""
    sel = (lambda a: a[mask]) if mask is not None else (lambda a: a)
    l1, pe, cr = (
        sel(c["l1"]).ravel(),
        sel(c["peak_err_bins"]).ravel(),
        sel(c["count_ratio"]).ravel(),
    )
    tr, te = sel(c["two_real"]).ravel(), sel(c["two_emu"]).ravel()
    return {
        "n": float(l1.size),
        "l1_median": float(np.median(l1)),
        "l1_p90": float(np.percentile(l1, 90)),
        "peak_err_median": float(np.median(pe)),
        "peak_err_p90": float(np.percentile(pe, 90)),
        "count_ratio_median": float(np.median(cr)),
        "count_ratio_p10": float(np.percentile(cr, 10)),
        "count_ratio_p90": float(np.percentile(cr, 90)),
        "two_real_share": float(tr.mean()),
        "two_emu_share": float(te.mean()),
        "two_found": float(te[tr].mean()) if tr.any() else float("nan"),
        "two_invented": float(te[~tr].mean()) if (~tr).any() else float("nan"),
    }


def table(c: dict[str, np.ndarray], caps: PosedCaptures) -> str:
    """The printed table: one row per file and fit / held-out split, then per zone."""
    head = (
        f"{'captures':<28}{'zones':>6}{'L1 med':>8}{'L1 p90':>8}{'peak p50':>9}{'peak p90':>9}"
        f"{'counts p10/50/90':>19}{'2 real':>8}{'2 emu':>7}{'found':>7}{'invent':>7}"
    )
    lines = [head]
    groups = [("all", np.ones(len(caps.source), bool))]
    for k, name in enumerate(caps.files):
        groups.append((f"{name} fit", (caps.source == k) & ~caps.held_out))
        groups.append((f"{name} held out", (caps.source == k) & caps.held_out))
    for label, mask in groups:
        s = summary(c, mask)
        lines.append(
            f"{label:<28}{int(s['n']):>6}{s['l1_median']:>8.3f}{s['l1_p90']:>8.3f}"
            f"{s['peak_err_median']:>9.2f}{s['peak_err_p90']:>9.2f}"
            f"{s['count_ratio_p10']:>7.2f}/{s['count_ratio_median']:.2f}/{s['count_ratio_p90']:<5.2f}"
            f"{s['two_real_share']:>8.2f}{s['two_emu_share']:>7.2f}{s['two_found']:>7.2f}"
            f"{s['two_invented']:>7.2f}"
        )
    lines.append(
        "per zone (all captures): "
        + " ".join(f"z{z} L1 {np.median(c['l1'][:, z]):.2f}" for z in range(9))
    )
    return "\n".join(lines)
