import numpy as np
import pytest

from drivers.errors import ModelError
from robot_app.detection import (
    DistanceModel,
    PeakModel,
    bin_to_range,
    range_to_bin,
    spline_peak_bins,
    trim_for_range,
)


@pytest.mark.parametrize("true_peak", [30.0, 30.3, 41.75, 55.5])
def test_spline_peak_finds_a_fractional_peak_to_a_tenth_of_a_bin(true_peak):
    bins = np.arange(128)
    h = 150 + 1e5 * np.exp(-0.5 * ((bins - true_peak) / 1.5) ** 2)
    assert abs(spline_peak_bins(h, (13, 73)) - true_peak) <= 0.1 + 1e-9


def test_spline_peak_is_vectorised_and_respects_the_window():
    bins = np.arange(128)
    h = np.stack([150 + 1e5 * np.exp(-0.5 * ((bins - p) / 1.5) ** 2) for p in (20.0, 90.0)])
    h[1, 40] += 5e3  # a small return inside the window; the big one at 90 is outside
    out = spline_peak_bins(h.reshape(2, 1, 128), (13, 73))
    assert out.shape == (2, 1)
    assert out[0, 0] == pytest.approx(20.0, abs=0.1)
    assert out[1, 0] == pytest.approx(40.0, abs=0.5)


def test_peak_model_on_real_data_knows_the_plane_distance(sweep):
    m = PeakModel().fit(sweep.histograms[70:90])
    feats = m._features(sweep.histograms[80:81], fitting=False)[0]
    assert np.median(feats) == pytest.approx(sweep.dist_to_plane_m[80], abs=0.02)


def test_distance_model_input_checks(sweep):
    m = DistanceModel().fit(sweep.distances_mm[60:90])
    with pytest.raises(ModelError, match="zones"):
        m.log_likelihood(np.zeros((3, 8)))
    with pytest.raises(ModelError, match=r"\(n, zones\)"):
        m.log_likelihood(np.zeros((3, 9, 1)))


def test_range_helpers_round_trip_and_trim():
    assert range_to_bin(0.0) == pytest.approx(12.5)
    assert bin_to_range(range_to_bin(0.37)) == pytest.approx(0.37)
    assert trim_for_range(0.4) == (13, 42)  # bins 13..41: 72.2 * 0.4 + 12.5 = 41.38
    assert trim_for_range(0.8) == (13, 71)
    with pytest.raises(ModelError, match="keeps no bins"):
        trim_for_range(0.001)
    with pytest.raises(ModelError, match="finite"):
        trim_for_range(float("nan"))
