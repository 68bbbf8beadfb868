"""The emulator against the lab's real posed captures of a pyramid (not a plane).

Needs ``../shared/data/lcspc-pyramid`` beside the repository (or ``$ROBOT_APP_SHARED``);
skips cleanly without it. ``pytest tests/sim/test_pyramid.py -s`` prints the table.
"""

import numpy as np
import pytest

from drivers.errors import ConfigError
from robot_app.emulator_fit import posed
from robot_app.emulator_fit.posed_fit import PosedFit
from sim.optics import default_optics


@pytest.fixture(scope="module")
def caps():
    try:
        return posed.load_pyramid()
    except ConfigError as err:
        pytest.skip(f"posed captures not available: {err}")


@pytest.fixture(scope="module")
def fitted():
    return PosedFit.load()


@pytest.fixture(scope="module")
def comparison(caps, fitted):
    c = posed.compare_all(caps, default_optics().with_unit(fitted.unit), fitted.setup)
    print("\n" + posed.table(c, caps))
    return c


def _summary(caps, comparison, held_out):
    return posed.summary(comparison, caps.held_out == held_out)


@pytest.mark.parametrize("held_out", [False, True])
def test_shapes_and_peaks_meet_the_targets(caps, comparison, held_out):
    s = _summary(caps, comparison, held_out)
    assert s["l1_median"] <= 0.20 and s["l1_p90"] <= 0.60, s
    assert s["peak_err_p90"] <= 3.0, s
    assert 0.8 <= s["count_ratio_median"] <= 1.25, s


@pytest.mark.parametrize("held_out", [False, True])
def test_two_returns_where_the_real_sensor_shows_them(caps, comparison, held_out):
    s = _summary(caps, comparison, held_out)
    assert s["two_found"] >= 0.70, s
    assert s["two_invented"] <= 0.08, s


def test_the_lab_boards_roll_is_minus_90_degrees(caps, fitted):
    # the zone table's roll -90 (VCSEL up) fits the captures far better than the others
    sub = posed.subset(caps, np.arange(len(caps.source)) % 4 == 0)
    op = default_optics().with_unit(fitted.unit)
    med = {
        roll: np.median(posed.compare_all(sub, op, fitted.setup, roll_deg=roll)["l1"])
        for roll in (-90.0, 0.0, 90.0, 180.0)
    }
    assert med[-90.0] < 0.5 * min(med[0.0], med[90.0], med[180.0]), med


def test_hard_cones_or_the_recorded_poses_are_worse(caps, fitted, comparison):
    # the zones' soft edges and spread matter, and so does the capture set's hand-eye
    # offset (its sensor offset along the axis also takes up most of a common time zero)
    pick = np.arange(len(caps.source)) % 4 == 1
    sub = posed.subset(caps, pick)
    op = default_optics().with_unit(fitted.unit)
    ours = np.median(comparison["l1"][pick])
    cones = np.median(
        posed.compare_all(sub, op.replace(edge_deg=0.0, spread=0.0), fitted.setup)["l1"]
    )
    recorded = np.median(posed.compare_all(sub, op)["l1"])
    assert ours < 0.85 * cones and ours < 0.5 * recorded, (ours, cones, recorded)
