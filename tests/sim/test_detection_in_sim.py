"""The pieces together: the paper's method on simulated frames beats distance-only baselines.

The centre sensor looks at clear solid carpet (30 frames at random places) to fit, then at
60 held-out clear frames and 30 frames of each of the paper's eight objects 0.25-0.6 m
ahead. Each comparison is the mean AUROC over three seed sets, against floors set from
the spread over eight other seed sets (``1000 s + ...``, s = 0..7; mean and sd of one
set, measured with this file's protocol on two versions of the emulator, the one this
branch started from and the one on main when it was written): each floor is the lower of
the two means less 2.5 standard errors of a three-set mean, so other seeds and the next
emulator pass too.

ours (mean +- sd of one set), emulator A / B; ours - best of peaks and distances, A / B
  tennis_ball 1.000 / 1.000; +0.13 / 0.000 (both 1.0)   glove 1.000 / 1.000; +0.06 / 0.000
  bottle_cap 0.967+-0.021 / 0.949+-0.028; +0.29 / +0.173+-0.040
  wall 0.970+-0.020 / 0.983+-0.014; +0.024+-0.025 / -0.003+-0.009
  sd_card 0.663+-0.028 / 0.644+-0.053; +0.141+-0.080 / +0.097+-0.052
  fork 0.996+-0.003 / 0.990+-0.010; +0.17 / +0.079+-0.049
  chair 0.974+-0.020 / 0.958+-0.024; +0.082+-0.055 / +0.072+-0.047
  cable 0.663+-0.056 / 0.642+-0.054; +0.105+-0.047 / +0.113+-0.036
"""

import numpy as np
import pytest

from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
from robot_app.evaluation.metrics import auroc
from tests.detection.sim_frames import floor_frames

SEED_SETS = (100, 101, 102)
# kind: (floor on our mean AUROC, least margin of ours over the best baseline's mean)
EXPECT = {
    "tennis_ball": (0.97, 0.0),
    "glove": (0.97, 0.0),
    "bottle_cap": (0.90, 0.10),
    "wall": (0.92, -0.03),
    "sd_card": (0.55, 0.01),
    "fork": (0.96, 0.0),
    "chair": (0.90, -0.01),
    "cable": (0.55, 0.03),
}


# the module's fixture fits and scores every object in simulation (~30 s): the slow suite
pytestmark = pytest.mark.slow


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
    assert ours - base > 0.04, (ours, base)  # measured +0.12 (A) and +0.066 (B)


def test_the_default_selection_does_not_run_to_the_edge_on_simulated_carpet(results, caplog):
    _, chosen = results
    for c, largest in chosen:
        assert c < largest - 5, chosen  # AIC takes 15 of 15 here (bench_calibration.py)
    # AIC ran to the edge (15 of 15) on the emulator before issue 20, whose frames then
    # carried ray-sampling noise; on shot-noise frames it need not, so that is not pinned
