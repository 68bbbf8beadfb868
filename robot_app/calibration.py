"""Calibration: collect frames of the clear floor while driving forward, fit, save.

``Calibrator`` is pure bookkeeping (frames in, "done" or "timed out" out); the loop drives
and feeds it. ``fit_detectors`` checks every sensor's frames and fits its detector,
refusing a sensor whose frames cannot make a model with a message that says which and why.
A models folder holds one model file per sensor, the calibration frames themselves
(``calibration.tmflog``, so ``calibrate --append`` can refit on this floor and earlier
ones: the paper's "All" model) and ``models.json`` (kind and range per sensor).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drivers.errors import FrameLogError, ModelError, ModelFileError
from drivers.framelog import FrameLogReader, FrameLogWriter
from drivers.tmf8820.frame import Frame
from robot_app.config import DetectorConfig
from robot_app.floor_union import MAX_FLOORS, FloorUnion, floor_file_stem
from robot_app.model_set import load_sensor_model, recover_model_set, save_model_set
from robot_app.sensor_models import SensorDetector, model_input

log = logging.getLogger(__name__)

CALIBRATION_FRAMES = "calibration.tmflog"
INDEX = "models.json"


class Calibrator:
    """Counts calibration frames per sensor until each has ``frames_per_sensor``."""

    def __init__(self, sensors: list[str], frames_per_sensor: int, time_limit_s: float) -> None:
        self.sensors = list(sensors)
        self.needed = int(frames_per_sensor)
        self.time_limit_s = float(time_limit_s)
        self.frames: dict[str, list[Frame]] = {s: [] for s in self.sensors}
        self.t0_s: float | None = None

    def add(self, frame: Frame) -> None:
        if self.t0_s is None:
            self.t0_s = frame.t_s
        got = self.frames.get(frame.sensor)
        if got is not None and len(got) < self.needed:
            got.append(frame)

    def counts(self) -> dict[str, int]:
        return {s: len(f) for s, f in self.frames.items()}

    @property
    def done(self) -> bool:
        return all(len(f) >= self.needed for f in self.frames.values())

    def timed_out(self, now_s: float) -> bool:
        return self.t0_s is not None and now_s - self.t0_s > self.time_limit_s and not self.done

    def shortfall(self) -> str:
        short = {s: n for s, n in self.counts().items() if n < self.needed}
        return ", ".join(f"{s} has {n}/{self.needed}" for s, n in short.items())


def fit_detectors(
    frames: dict[str, list[Frame]],
    *,
    kind: str,
    cfg: DetectorConfig,
    ranges_m: dict[str, float],
    progress: Callable[[str], None] | None = None,
) -> dict[str, SensorDetector]:
    """Fit one detector per sensor; ``ModelError`` names the first sensor that fails."""
    out = {}
    for i, (name, fs) in enumerate(frames.items(), 1):
        if progress:
            progress(f"fitting {name} ({i}/{len(frames)}, {len(fs)} frames)")
        out[name] = SensorDetector.fit(name, kind, cfg, ranges_m[name], fs)
    return out


@dataclass(frozen=True)
class Validation:
    """One sensor's model checked on frames it was not fitted on."""

    sensor: str
    frames: int
    flagged: int  # frames with p <= target_fpr
    allowed: int  # at most this many flagged frames pass
    log_evidence: float  # log of the product of the frames' e-values
    alarm: bool  # the budgeted sequential test blocked on them

    @property
    def ok(self) -> bool:
        return (
            self.flagged <= self.allowed
            and self.log_evidence < math.log(1.0 / VALIDATION_LEVEL)
            and not self.alarm
        )

    def why(self) -> str:
        parts = [f"{self.flagged} of {self.frames} validation frames flagged (at most "
                 f"{self.allowed} expected)"]
        if self.log_evidence >= math.log(1.0 / VALIDATION_LEVEL):
            parts.append(f"evidence against the model {math.exp(min(self.log_evidence, 700)):.3g}"
                         f" (over {1 / VALIDATION_LEVEL:g})")
        if self.alarm:
            parts.append("the budgeted test would have stopped the robot")
        return "; ".join(parts)


VALIDATION_LEVEL = 0.01  # the validation stretch's test: a 1 % chance of refitting a good model


def validate_detector(
    detector: SensorDetector, frames: list[Frame], *, alarm_frames: float, clear_m: int = 3
) -> Validation:
    """Check a fitted detector on ``frames`` it never saw (the validation stretch).

    Three tests, all at about ``VALIDATION_LEVEL`` for a model that fits the floor:
    the number of frames with ``p <= target_fpr`` is within the binomial's upper
    ``1 - VALIDATION_LEVEL`` quantile; the product of the frames' e-values (a test
    martingale: Ville's inequality) stays below ``1 / VALIDATION_LEVEL``; and the
    robot's own budgeted test (``alarm_frames``) does not block on them.
    """
    from scipy.stats import binom

    from robot_app.evidence import SequentialBlocker, log_e_value

    x = model_input(detector.kind, frames, detector.range_m)
    s = detector.model.score(x)
    fpr = float(detector.model.target_fpr)
    flagged = int(np.count_nonzero(s["p_value"] <= fpr + 1e-12))
    allowed = int(binom.ppf(1.0 - VALIDATION_LEVEL, len(frames), fpr))
    blocker = SequentialBlocker(alarm_frames, clear_m=clear_m, release_p=fpr)
    log_evidence, alarm = 0.0, False
    for lp in s["log_p_value"]:
        log_evidence += log_e_value(float(lp))
        alarm = blocker.update_log_p(float(lp)) or alarm
    return Validation(detector.sensor, len(frames), flagged, allowed, log_evidence, alarm)


def save_models(
    directory: Path, detectors: dict[str, SensorDetector], frames: dict[str, list[Frame]]
) -> None:
    """Write every model, the calibration frames and the index into ``directory``. A
    write the disk refuses (a full disk) names the folder."""
    directory = Path(directory)
    try:
        save_model_set(directory, detectors, lambda d: _save_models(d, detectors, frames))
    except OSError as err:
        if err.filename:
            raise
        why = f"{err.strerror or err} (saving the models)"
        raise OSError(err.errno, why, str(directory)) from err


def _save_models(
    directory: Path, detectors: dict[str, SensorDetector], frames: dict[str, list[Frame]]
) -> None:
    directory.mkdir(parents=True, exist_ok=True)
    index = {}
    for name, d in detectors.items():
        d.save(directory)
        index[name] = {
            "kind": d.kind,
            "range_m": d.range_m,
            "hash": d.hash,
            "frames": len(frames.get(name, [])),
        }
        if isinstance(d, FloorUnion):  # learned floors: one file each, in order
            index[name]["floors"] = [m.hash for m in d.members]
    cal = directory / CALIBRATION_FRAMES
    tmp = cal.with_suffix(".tmp")
    tmp.unlink(missing_ok=True)
    with FrameLogWriter(tmp, metadata={"what": "calibration frames"}) as w:
        for fs in frames.values():
            for f in fs:
                w.write(f)
    tmp.replace(cal)
    (directory / INDEX).write_text(json.dumps(index, indent=2) + "\n", encoding="utf-8")


def read_index(directory: Path) -> dict:
    recover_model_set(directory)  # a save that died mid-way: the old set or the new
    path = Path(directory) / INDEX
    try:
        index = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise ModelFileError(f"{directory}: not a models folder (no {INDEX})") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ModelFileError(f"{path}: unreadable: {err}") from err
    if not isinstance(index, dict) or not all(
        isinstance(v, dict) and {"kind", "range_m"} <= set(v) for v in index.values()
    ):
        raise ModelFileError(f"{path}: expected {{sensor: {{kind, range_m, ...}}}}")
    return index


def load_models(
    directory: Path, sensors: list[str], *, kind: str, ranges_m: dict[str, float]
) -> dict[str, SensorDetector]:
    """Load saved models for ``sensors``; refuses a missing sensor, another detector kind
    or another range than the config asks for."""
    directory = Path(directory)
    index = read_index(directory)
    out = {}
    for name in sensors:
        if name not in index:
            raise ModelFileError(
                f"{directory}: no model for sensor {name!r} (it has {sorted(index)})"
            )
        entry = index[name]
        if entry["kind"] != kind:
            raise ModelFileError(
                f"{directory}: the model of {name!r} is a {entry['kind']} model; "
                f"the config asks for {kind}"
            )
        if abs(float(entry["range_m"]) - ranges_m[name]) > 1e-9:
            raise ModelFileError(
                f"{directory}: the model of {name!r} was fitted for range {entry['range_m']} m; "
                f"the config asks for {ranges_m[name]} m (recalibrate, or change range_m)"
            )
        floors = entry.get("floors")
        if floors is None:
            out[name] = _load_floor(directory, name, 0, kind, ranges_m[name], entry.get("hash"))
            continue
        if not (isinstance(floors, list) and 1 <= len(floors) <= MAX_FLOORS):
            raise ModelFileError(
                f"{directory / INDEX}: {name!r}.floors must list 1 to {MAX_FLOORS} model "
                f"hashes, got {floors!r}"
            )
        members = [
            _load_floor(directory, name, k, kind, ranges_m[name], h) for k, h in enumerate(floors)
        ]
        out[name] = FloorUnion(members)
        if entry.get("hash") and out[name].hash != entry["hash"]:
            raise ModelFileError(
                f"{directory / INDEX}: the floors of {name!r} hash to {out[name].hash}, "
                f"not the {entry['hash']} it records: the index was edited"
            )
    return out


def _load_floor(
    directory: Path, sensor: str, k: int, kind: str, range_m: float, expected: str | None
) -> SensorDetector:
    """Floor ``k`` of ``sensor`` (``floor_union.floor_file_stem``), its hash checked
    against the one the index records."""
    stem = floor_file_stem(sensor, k)
    det = load_sensor_model(directory, stem, kind, range_m)
    if expected and det.hash != expected:
        raise ModelFileError(
            f"{directory / f'{stem}.npz'}: its model (hash {det.hash}) is not the one "
            f"{INDEX} records for {sensor!r} (hash {expected}): the file was replaced "
            "or changed; recalibrate, or restore the folder as it was saved"
        )
    return dataclasses.replace(det, sensor=sensor) if stem != sensor else det


def load_calibration_frames(directory: Path) -> dict[str, list[Frame]]:
    path = Path(directory) / CALIBRATION_FRAMES
    try:
        frames = FrameLogReader(path).read_all()
    except FrameLogError as err:
        raise ModelError(f"{directory}: cannot read its calibration frames: {err}") from err
    out: dict[str, list[Frame]] = {}
    for f in frames:
        out.setdefault(f.sensor, []).append(f)
    return out
