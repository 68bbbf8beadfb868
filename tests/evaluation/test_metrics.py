import numpy as np
import pytest

from drivers.tmf8820.zones import zone_rows_cols
from robot_app.evaluation.metrics import (
    auroc,
    cliff_range,
    column_accuracy,
    column_of_azimuth,
    detection_rate_by_distance,
    roc_points,
    threshold_at_fpr,
)


def test_auroc_perfect_chance_and_inverted():
    assert auroc([0, 1, 2], [3, 4]) == 1.0
    assert auroc([3, 4], [0, 1, 2]) == 0.0
    rng = np.random.default_rng(0)
    assert abs(auroc(rng.normal(size=4000), rng.normal(size=4000)) - 0.5) < 0.03
    with pytest.raises(ValueError):
        auroc([], [1.0])


def test_threshold_keeps_the_false_positive_budget():
    rng = np.random.default_rng(1)
    planar = rng.normal(size=1000)
    for fpr in (0.0, 0.01, 0.05, 0.2):
        t = threshold_at_fpr(planar, fpr)
        assert np.mean(planar > t) <= fpr
        # and it is the lowest such threshold: one step lower breaks the budget
        lower = np.sort(planar)[np.searchsorted(np.sort(planar), t) - 1]
        assert np.mean(planar > lower) > fpr


def test_detection_rate_by_distance_known_answer():
    planar = np.arange(20.0)  # 5% of 20 = 1 frame may lie above: t = 18
    dev = np.array([19.5, 10.0, 30.0, 18.0])
    dist = np.array([0.15, 0.15, 0.25, 0.25])
    r = detection_rate_by_distance(planar, dev, dist, np.array([0.1, 0.2, 0.3, 0.4]), 0.05)
    assert r["threshold"] == 18.0 and r["fpr"] == 0.05
    assert r["rate"][:2] == [0.5, 0.5] and np.isnan(r["rate"][2])  # 18.0 is not above 18
    assert r["n"] == [2, 2, 0]
    with pytest.raises(ValueError):
        detection_rate_by_distance(planar, dev, dist[:2], np.array([0.1, 0.2]))


def test_cliff_range_known_answer():
    planar = np.array([0.0, 1.0, 2.0])  # threshold: the highest planar score, 2
    d = np.repeat([0.05, 0.10, 0.15, 0.20, 0.25, 0.30], 2)
    cliff = np.array([3, 4, 5, 2.5, 1, 3, 0, 0, 3, 0, 0, 0], dtype=float)
    r = cliff_range(planar, cliff, d)
    assert r["threshold"] == 2.0
    assert r["rate"] == [1.0, 1.0, 0.5, 0.0, 0.5, 0.0]
    assert r["range_m"] == 0.10 and r["beyond_m"] == 0.30
    # the nearest cliff already missed: range 0; every cliff detected: the farthest, and
    # no distance from which none is
    assert cliff_range(planar, np.array([2.0, 9.0]), np.array([0.05, 0.10]))["range_m"] == 0.0
    full = cliff_range(planar, np.array([9.0, 9.0]), np.array([0.05, 0.10]))
    assert full["range_m"] == 0.10 and np.isnan(full["beyond_m"])
    # a planar frame scoring like a cliff raises the threshold: that cliff no longer counts
    assert (
        cliff_range(np.array([0.0, 4.0]), np.array([3.0, 5.0]), np.array([0.05, 0.1]))["range_m"]
        == 0.0
    )


def test_roc_points_run_corner_to_corner():
    r = roc_points([0, 1, 2], [1.5, 3])
    assert r["fpr"][0] == 0 and r["tpr"][0] == 0 and r["fpr"][-1] == 1 and r["tpr"][-1] == 1
    assert np.all(np.diff(r["fpr"]) >= 0) and np.all(np.diff(r["tpr"]) >= 0)
    # the area under the points is the AUROC
    assert np.trapezoid(r["tpr"], r["fpr"]) == pytest.approx(auroc([0, 1, 2], [1.5, 3]))


def test_column_accuracy_and_columns_of_bearings():
    # zone 0 is the top-right zone at roll 0 (column 2), zone 2 the top-left (column 0)
    _, cols = zone_rows_cols(0.0)
    assert cols[0] == 2 and cols[2] == 0 and cols[4] == 1
    scores = np.zeros((3, 9))
    scores[0, 2] = 1.0  # left
    scores[1, 4] = 1.0  # centre
    scores[2, 8] = 1.0  # bottom-left: column 0, but the truth is right
    r = column_accuracy(scores, np.array([0, 1, 2]), cols)
    assert r["accuracy"] == pytest.approx(2 / 3) and r["n"] == 3
    assert r["confusion"] == [[1, 0, 0], [0, 1, 0], [1, 0, 0]]
    assert r["majority_baseline"] == pytest.approx(1 / 3)
    # bearings (left +) -> column (0 = left), and mirrored by a half turn of the package
    az = np.array([12.0, 3.0, -3.0, -12.0])
    assert column_of_azimuth(az, 0.0).tolist() == [0, 1, 1, 2]
    assert column_of_azimuth(az, 180.0).tolist() == [0, 1, 1, 2]  # bearings stay bearings
