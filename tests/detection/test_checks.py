"""Unusable calibration frames are refused with the sensor's name and the reason."""

import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection import PeakModel, SurfaceModel, check_calibration_frames
from tests.conftest import synthetic_frames


def _good(n=20, seed=0):
    return synthetic_frames(n, np.random.default_rng(seed)).astype(np.int64)


def test_good_frames_pass(sweep):
    check_calibration_frames(_good(), name="left")
    check_calibration_frames(sweep.histograms[4:], name="lab")  # real captures, 8-40 cm


def _dead(h):
    h[3] = 0


def _flat(h):
    h[5] = 180


def _ceiling(h):
    h[2, 4, 30] = 2**24 - 1


def _flat_top(h):
    h[7, 1, 29:33] = 250_000


def _identical(h):
    h[9] = h[4]


def _dead_zone(h):
    h[:, 6] = 0


def _blind_zone(h):
    h[:, 8] = np.random.default_rng(1).poisson(150, h[:, 8].shape)


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (_dead, "all zero .*frame 3"),
        (_flat, "no return in any zone .*frame 5"),
        (_ceiling, "24-bit ceiling .*frame 2, zone 4"),
        (_flat_top, "clipped flat .*frame 7, zone 1"),
        (_identical, r"\[4, 9\] are identical"),
        (_dead_zone, r"zone\(s\) \[6\] are all zero"),
        (_blind_zone, r"zone\(s\) \[8\] show no return"),
    ],
)
def test_unusable_frames_are_refused_by_name(damage, message):
    h = _good()
    damage(h)
    with pytest.raises(ModelError, match="front: calibration frames"):
        check_calibration_frames(h, name="front")
    with pytest.raises(ModelError, match=message):
        check_calibration_frames(h, name="front")
    with pytest.raises(ModelError, match=message):
        SurfaceModel().fit(h)  # fit checks first: no convergence warnings, no silent model


def test_shapes_and_values():
    with pytest.raises(ModelError, match="none to fit"):
        check_calibration_frames(np.zeros((0, 9, 128)))
    with pytest.raises(ModelError, match=r"shape \(n, zones, bins\)"):
        check_calibration_frames(np.zeros((9, 128)))
    h = _good().astype(float)
    h[1, 1, 1] = np.nan
    with pytest.raises(ModelError, match=r"sensor: .*NaN"):
        check_calibration_frames(h)


def test_the_floor_must_show_inside_the_trim():
    h = _good()  # the pulse sits near bin 30
    check_calibration_frames(h, trim=(13, 40))
    with pytest.raises(ModelError, match="never see the floor"):
        check_calibration_frames(h, trim=(100, 128))
    # fitting checks the whole histogram: a zone that meets the floor only beyond the
    # detection range (a forward-looking mount's top row) is usable, its clear view is empty
    PeakModel(window=(100, 128)).fit(h)
