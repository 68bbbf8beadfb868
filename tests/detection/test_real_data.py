"""The paper's definition on real captures: a plane seen from another distance deviates."""

import numpy as np
import pytest

from robot_app.detection import SurfaceModel
from robot_app.evaluation.datasets import band_split
from robot_app.evaluation.metrics import auroc


@pytest.mark.parametrize("centre_m", [0.20, 0.28])
def test_auroc_against_planes_at_other_distances(sweep, centre_m):
    fit_i, held_i = band_split(sweep.dist_to_plane_m, centre_m)
    assert len(fit_i) == 6 and len(held_i) == 5
    m = SurfaceModel().fit(sweep.histograms[fit_i])
    score = -m.log_likelihood(sweep.histograms)
    off = np.abs(sweep.dist_to_plane_m - centre_m)
    near = (off >= 0.02 - 1e-9) & (off <= 0.05 + 1e-9)
    far = off > 0.05 + 1e-9
    assert near.sum() >= 20 and far.sum() >= 100
    assert auroc(score[held_i], score[near]) >= 0.95
    assert auroc(score[held_i], score[far]) >= 0.99
