"""One sensor's floors: a frame is planar when any floor it has learned calls it so.

The paper's "All" model is one mixture fitted on the frames of every floor. Built online
that way (refitting one mixture on paper and carpet frames together), it is wider than
either floor's own model, and the frames of an edge fall inside it: a robot that had
learned a carpet drove off the paper's side edge (a test world, ``tests/app/
test_floor_learning.py``). So a learned floor gets a model of its own, fitted on its
frames alone, and the sensor's detection is the union of its floors: the frame's p-value
is the largest of the floors' p-values, and the detection (zones, located deviations) is
that floor's.

Why this keeps the budget: on a floor the sensor learned, that floor's p-value is at
least uniform, so the largest of several is too (``max_k p_k >= p_true``): the per-frame
false-positive rate on any learned floor is at most the target. What it costs: a frame
that some floor's model accepts is planar, so each floor added widens what is accepted,
by that floor's own model only; scoring costs more with each floor (``MAX_FLOORS``), if
less than a pass each: the floors' features are computed once and all their mixtures
scored together (``robot_app.detection.scoring_group``).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from drivers.tmf8820.frame import Frame
from robot_app.detection.scoring_group import ScoringGroup
from robot_app.records import Detection
from robot_app.sensor_models import SensorDetector, model_input

MAX_FLOORS = 8  # floors per sensor (the calibrated one included); more are not learned


def union_hash(hashes: list[str]) -> str:
    """The hash of one floor is its model's; of several, of their hashes in order."""
    if len(hashes) == 1:
        return hashes[0]
    return hashlib.sha256(",".join(hashes).encode()).hexdigest()[:16]


class FloorUnion:
    """The floors of one sensor (``members``: one ``SensorDetector`` each, the calibrated
    floor first), used where a ``SensorDetector`` is."""

    def __init__(self, members: list[SensorDetector]) -> None:
        if not members:
            raise ValueError("a floor union needs at least one floor")
        first = members[0]
        for m in members[1:]:
            if (m.sensor, m.kind, m.range_m) != (first.sensor, first.kind, first.range_m):
                raise ValueError(
                    f"floors of {first.sensor!r} must share sensor, kind and range; got "
                    f"{(m.sensor, m.kind, m.range_m)}"
                )
        self.members = list(members)
        self.sensor, self.kind, self.range_m = first.sensor, first.kind, first.range_m
        self.hash = union_hash([m.hash for m in self.members])
        self._chosen = 0
        self._group = ScoringGroup([m.model for m in self.members])  # (members never change)

    @classmethod
    def of(cls, det: SensorDetector | FloorUnion) -> FloorUnion:
        return det if isinstance(det, FloorUnion) else cls([det])

    def add(self, floor: SensorDetector) -> FloorUnion:
        return FloorUnion([*self.members, floor])

    @property
    def model(self):
        """The model of the floor that explained the latest frame best (for views)."""
        return self.members[self._chosen].model

    @property
    def locates(self) -> bool:
        """Whether the floor that explained the latest frame best locates (a template)."""
        return self.members[self._chosen].locates

    def detect(self, frame: Frame, seq: int) -> Detection:
        if len(self.members) == 1:
            return self.members[0].detect(frame, seq)
        # every floor scores the frame, in one pass (the features once: the floors share
        # sensor, kind and range); only the one kept locates (as costly as scoring)
        scores = self._group.score(model_input(self.kind, frame, self.range_m))
        lp = np.array([float(s["log_p_value"][0]) for s in scores], dtype=np.float64)
        lp = np.where(np.isfinite(lp), lp, -np.inf)
        self._chosen = int(np.argmax(lp))
        chosen = self.members[self._chosen]
        best = chosen.detection(frame, seq, scores[self._chosen], locating=False)
        located = chosen.located_in(frame) if best.is_deviation else ()
        return dataclasses.replace(best, model_hash=self.hash, located=located)

    def summary(self) -> dict:
        s = self.members[0].summary()
        return {**s, "floors": len(self.members), "hash": self.hash}

    def save(self, directory):
        """Every floor's model: ``<sensor>.npz`` (the calibrated floor), then
        ``<sensor>.floor<k>.npz``; the index lists their hashes (``floor_files``)."""
        from robot_app.model_set import model_file

        paths = []
        for k, m in enumerate(self.members):
            path = model_file(directory, floor_file_stem(self.sensor, k))
            m.model.save(path)
            paths.append(path)
        return paths[0]


def floor_file_stem(sensor: str, k: int) -> str:
    """``<sensor>`` for the calibrated floor (k = 0), ``<sensor>.floor<k>`` after it."""
    return sensor if k == 0 else f"{sensor}.floor{k}"
