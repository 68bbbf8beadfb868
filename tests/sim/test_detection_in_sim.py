"""The pieces together: the paper's method on simulated frames beats distance-only baselines.

The centre sensor looks at clear solid carpet (30 frames at random places) to fit, then at
60 held-out clear frames and 30 frames of each of the paper's eight objects 0.25-0.6 m
ahead. Each comparison is the mean AUROC over three seed sets, against floors set from
the spread over eight other seed sets (``1000 s + ...``, s = 0..7; mean and sd per seed
set measured with this file's protocol, see the table below): the floor is the mean less
at least 2.5 standard errors of a three-set mean, so another choice of seeds passes too.

measured over 8 seed sets (mean +- sd of one set; defaults: cv selection): ours / best of
peaks and distances
  bottle_cap 0.967+-0.021 / 0.68   cable 0.663+-0.056 / 0.56   chair 0.974+-0.020 / 0.89
  fork 0.996+-0.003 / 0.82   glove 1.000 / 0.94   sd_card 0.663+-0.028 / 0.52
  tennis_ball 1.000 / 0.87   wall 0.970+-0.020 / 0.95 (ours - best baseline: +0.024+-0.025)
"""

import logging

import numpy as np
import pytest

from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
from robot_app.evaluation.metrics import auroc
from tests.detection.sim_frames import floor_frames

SEED_SETS = (100, 101, 102)
# kind: (floor on our mean AUROC, least margin of ours over the best baseline's mean)
EXPECT = {
    "tennis_ball": (0.97, 0.05),
    "glove": (0.97, 0.0),
    "bottle_cap": (0.90, 0.10),
    "wall": (0.92, -0.03),
    "sd_card": (0.60, 0.02),
    "fork": (0.96, 0.05),
    "chair": (0.92, -0.01),
    "cable": (0.55, 0.03),
}


@pytest.fixture(scope="module")
def results():
    """AUROC per seed set, method and object kind; and our fits' component counts."""
    out = {m: {k: [] for k in EXPECT} for m in ("ours", "peaks", "distances")}
    chosen = []
    for s in SEED_SETS:
        fit = floor_frames(30, 1000 * s + 1, distances=True)
        held = floor_frames(60, 1000 * s + 2, distances=True)
        objs = {
            k: floor_frames(30, 1000 * s + 10 + j, kind=k, distances=True)
            for j, k in enumerate(EXPECT)
        }
        for name, model, which in (
            ("ours", SurfaceModel(), 0),
            ("peaks", PeakModel(), 0),
            ("distances", DistanceModel(), 1),
        ):
            model.fit(fit[which])
            clear = -model.log_likelihood(held[which])
            for k in EXPECT:
                out[name][k].append(auroc(clear, -model.log_likelihood(objs[k][which])))
            if name == "ours":
                chosen.append((model.n_components_, int(model.components_tried_.max())))
    return out, chosen


@pytest.mark.parametrize("kind", list(EXPECT))
def test_histograms_beat_distance_only_baselines(results, kind):
    auc, _ = results
    floor, margin = EXPECT[kind]
    ours = float(np.mean(auc["ours"][kind]))
    best = max(np.mean(auc["peaks"][kind]), np.mean(auc["distances"][kind]))
    assert ours >= floor, (kind, auc["ours"][kind])
    assert ours - best >= margin, (kind, ours, best)


def test_on_average_over_the_objects_the_margin_is_large(results):
    auc, _ = results
    ours = np.mean([auc["ours"][k] for k in EXPECT])
    base = np.mean([np.maximum(auc["peaks"][k], auc["distances"][k]) for k in EXPECT])
    assert ours - base > 0.08, (ours, base)


def test_the_default_selection_does_not_run_to_the_edge_on_simulated_carpet(results, caplog):
    _, chosen = results
    for c, largest in chosen:
        assert c < largest - 5, chosen  # AIC takes 15 of 15 here (bench_calibration.py)
    with caplog.at_level(logging.WARNING, logger="robot_app.detection.detector"):
        SurfaceModel(selection="aic").fit(floor_frames(30, 1000 * SEED_SETS[0] + 1))
    assert "the largest tried" in caplog.text
