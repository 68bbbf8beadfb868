"""The calibration's validation stretch: a model that holds on new clear frames passes;
one whose validation frames hold a deviation fails, and the core extends, then refuses."""

from __future__ import annotations

import pytest

from drivers.tmf8820.frame import Frame
from robot_app.calibration import validate_detector
from robot_app.config import DetectorConfig
from robot_app.evidence import alarm_frames
from robot_app.sensor_models import SensorDetector
from tests.detection.sim_frames import floor_frames


def _frames(h, t0=0.0):
    import numpy as np

    return [
        Frame(
            sensor="centre",
            t_s=t0 + 0.25 * i,
            histograms=hh,
            reference=np.zeros(128, np.uint32),
            distances_mm=np.zeros(9, np.uint16),
            confidences=np.zeros(9, np.uint8),
        )
        for i, hh in enumerate(h)
    ]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_clear_validation_frames_pass_and_a_wall_in_them_fails(seed):
    fit = _frames(floor_frames(30, seed, rays_per_zone=64))
    d = SensorDetector.fit("centre", "histogram", DetectorConfig(), 0.5, fit)
    a = alarm_frames(1.0, 3, 0.25)
    clear = validate_detector(d, _frames(floor_frames(15, seed + 100, rays_per_zone=64)), alarm_frames=a)
    assert clear.ok, clear.why()
    wall = _frames(
        floor_frames(15, seed + 200, kind="wall", rays_per_zone=64, ahead_m=(0.15, 0.3))
    )
    bad = validate_detector(d, wall, alarm_frames=a)
    assert not bad.ok and bad.alarm and bad.flagged > bad.allowed, bad.why()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_new_floors_last_frames_that_locate_an_object_are_something_ahead(seed):
    """When a new floor's model fails on its last frames, the core drives on and refits,
    unless those frames locate a deviation against the new floor's own template that its
    first frames did not: then something is ahead (driving on would take it into the
    model and run it over). Clear last frames are the floor's variety, not that."""
    from robot_app.core import _located_ahead

    fit = _frames(floor_frames(20, seed, rays_per_zone=64))
    d = SensorDetector.fit("centre", "histogram", DetectorConfig(), 0.5, fit)
    clear = _frames(floor_frames(10, seed + 100, rays_per_zone=64), t0=5.0)
    assert _located_ahead(d, fit, clear) == ""
    ball = _frames(
        floor_frames(10, seed + 200, kind="tennis_ball", rays_per_zone=64, ahead_m=(0.2, 0.35)),
        t0=5.0,
    )
    why = _located_ahead(d, fit, ball)
    assert "of its last 10 frames locate an earlier return" in why, why
    # the same frames, had the fit frames located as often, are the floor's own
    assert _located_ahead(d, ball, ball) == ""
