import numpy as np
import pytest

from robot_app.evaluation.metrics import auroc, threshold_at_fpr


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
