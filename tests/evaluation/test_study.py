"""The experiments on tiny synthetic datasets whose answers are known."""

import numpy as np
import pytest

from robot_app.evaluation import study
from robot_app.evaluation.datasets import EMPTY, Dataset
from tests.conftest import synthetic_frames


def _dataset(seed: int, bump_counts: float = 4e4) -> Dataset:
    """Two surfaces; per surface 20 planar frames to fit, 20 to test, and 20 with an
    object (a second return) in zone 0, which looks out to the right (bearing -11 deg)."""
    rng = np.random.default_rng(seed)
    parts, surface, obj, split = [], [], [], []
    for s, peak in (("a", 30.0), ("b", 34.0)):
        parts += [synthetic_frames(40, rng, peak_bin=peak)]
        parts += [synthetic_frames(20, rng, peak_bin=peak, bump_zone=0, bump_counts=bump_counts)]
        surface += [s] * 60
        obj += [EMPTY] * 40 + ["box"] * 20
        split += ["fit"] * 20 + ["test"] * 40
    h = np.concatenate(parts)
    n = h.shape[0]
    obj = np.array(obj)
    return Dataset(
        histograms=h,
        distances_mm=rng.normal(300, 5, size=(n, 9)),
        surface=np.array(surface),
        object=obj,
        distance_m=np.where(obj == EMPTY, np.nan, rng.uniform(0.1, 0.8, n)),
        split=np.array(split),
        azimuth_deg=np.where(obj == EMPTY, np.nan, -11.0),
        meta={"kind": "synthetic", "roll_deg": 0.0},
        source="synthetic",
    )


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_clear_object_is_found_and_located(seed):
    ds = _dataset(seed)
    fitted = study.fit_methods(ds)
    t1 = study.auroc_table(fitted)
    assert t1["auroc"]["histogram"] == 1.0 and t1["per_object"]["histogram"]["box"] == 1.0
    # the distances carry no information here (random): near chance
    assert 0.25 < t1["auroc"]["distances"] < 0.75
    loc = study.localisation(fitted, 0.0)
    assert loc["histogram"]["accuracy"] >= 0.95 and loc["histogram"]["n"] == 40
    assert loc["histogram"]["confusion"][2][2] >= 38  # truth: right column
    cal = study.calibrated_fpr(fitted)["histogram"]
    assert cal["n_planar"] == 40 and cal["tpr"] == 1.0 and cal["fpr"] <= 0.15
    dvd = study.detection_vs_distance(fitted)["histogram"]
    assert dvd["fpr"] < 0.05 and all(r == 1.0 for r in dvd["rate"] if not np.isnan(r))


@pytest.mark.slow
def test_tables_two_and_three_and_the_curve_on_a_tiny_dataset():
    ds = _dataset(5, bump_counts=3e3)  # a faint object: AUROC below 1 somewhere
    per = study.per_surface(ds)
    assert set(per) == {"a", "b", "average"}
    assert per["a"]["n_fit"] == {"all": 40, "test_only": 20, "all_but_test": 20}
    for k in ("all", "test_only", "all_but_test"):
        assert per["average"][k] == pytest.approx(np.mean([per["a"][k], per["b"][k]]))
    # a model of the other surface only (peak 4 bins away) calls the test planes deviant
    assert per["a"]["all_but_test"] < per["a"]["test_only"]
    ab = study.ablation(ds)
    assert [k for k, _ in study.ABLATIONS] == list(ab)
    curve = study.fit_samples_curve(ds, [1, 2, 5, 20], repeats=3, workers=1)
    # 1 per surface (2 frames) is too few to fit and calibrate: left out
    assert curve["per_surface"] == [2, 5, 20] and curve["total"] == [4, 10, 40]
    for lo, mean, hi in zip(curve["min"], curve["mean"], curve["max"]):
        assert lo <= mean <= hi
    # 20 of 20 per surface: every repeat fits the same frames (only EM seeds differ)
    assert curve["max"][2] - curve["min"][2] < 0.05


def test_the_paper_setting_is_used_where_the_model_offers_it():
    m = study.paper_model("histogram")
    params = m.get_params()
    if "selection" in params:
        assert params["selection"] == "aic"
    assert list(params["components"]) == list(range(1, 16))
