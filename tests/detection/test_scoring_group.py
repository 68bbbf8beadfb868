"""Several detectors scored together (``ScoringGroup``, what a sensor's floors use) give
what a plain computation from each model's learned arrays gives, frame by frame.

The reference below is written from the definitions (the module docstrings of
``preprocess``, ``mixture``, ``detector`` and ``tail``), not from the fast code: each
zone's window, ambient-removed and divided by its L1 norm; every mixture's log-density as
a log-sum-exp over components of the direct squared distance; the frame statistic per
fold model; the conformal count by a loop over the folds' references; the tail's
p-value summed over folds. Emulated carpet frames, clear and with a wall ahead, three
seeds. Tolerances: log-likelihoods and log p-values to 1e-9 relative, p-values and
flags exactly (a count moves only if a query ties a reference to rounding).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.special import logsumexp

from robot_app.detection import (
    PeakModel,
    SurfaceModel,
    ambient_level,
    trim_for_range,
    zone_trims_for_range,
)
from robot_app.detection.scoring_group import ScoringGroup
from robot_app.detection.tail import fit_tail
from tests.detection.sim_frames import floor_frames

RTOL = 1e-9


def reference_features(model: SurfaceModel, h: np.ndarray) -> np.ndarray:
    """Zone by zone: ``(h - ambient)`` over the window, divided by its L1 norm."""
    trims = model.trim_ if np.ndim(model.trim_[0]) else (model.trim_,) * h.shape[1]
    rows = []
    for frame in h.astype(np.float64):
        parts = []
        for z, (a, b) in enumerate(trims):
            r = frame[z] - ambient_level(frame[z], model.sigma)
            basis = r[a:b] if model.norm_range == "trim" else r
            l1 = np.abs(basis).sum()
            parts.append(r[a:b] / l1 if l1 > 0 else r[a:b])
        rows.append(np.concatenate(parts))
    return np.array(rows)


def reference_log_density(mix, x: np.ndarray, cols: slice) -> np.ndarray:
    """``log sum_c w_c prod_b N(x_b; mu_cb, var_c)`` over the features ``cols``."""
    xs, mu = x[:, cols], mix.means[:, cols]
    d = xs.shape[1]
    sq = ((xs[:, None, :] - mu[None, :, :]) ** 2).sum(axis=2)  # (n, c)
    comp = (
        np.log(mix.weights) - 0.5 * d * np.log(2 * np.pi * mix.variances) - 0.5 * sq / mix.variances
    )
    return logsumexp(comp, axis=1)


def reference_score(model: SurfaceModel, h: np.ndarray) -> dict[str, np.ndarray]:
    x = reference_features(model, h)
    sizes = model._groups()
    sizes = [x.shape[1] // sizes] * sizes if isinstance(sizes, int) else list(sizes)
    edges = np.concatenate([[0], np.cumsum(sizes)])
    zones = [slice(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True)]

    def zone_ll(mix):
        return np.stack([reference_log_density(mix, x, z) for z in zones], axis=1)

    n, n_ref = len(x), len(model.calibration_statistic_)
    count, zone_count, stats = np.zeros(n), np.zeros((n, len(zones))), []
    for k, mix in enumerate(model.fold_mixtures_):
        zl = zone_ll(mix)
        t = ((zl - model.fold_zone_center_[k]) / model.fold_zone_scale_[k]).min(axis=1)
        stats.append(t)
        mine = model.calibration_fold_ == k
        for i in range(n):
            count[i] += np.sum(model.calibration_statistic_[mine] <= t[i])
            zone_count[i] += np.sum(model.calibration_zone_log_likelihood_[mine] <= zl[i], axis=0)
    p = (1 + count) / (n_ref + 1)
    tail = fit_tail(model.calibration_statistic_)
    weights = np.bincount(model.calibration_fold_) / n_ref
    # log sum_k w_k P_tail(S <= t_k), in logs: a wall's p-value is below the least double
    log_tail = logsumexp(
        [np.log(w) + tail.log_mass + np.minimum(t - tail.u, 0.0) / tail.beta
         for w, t in zip(weights, stats, strict=True)],
        axis=0,
    )  # fmt: skip
    in_tail = p <= (tail.m + 1) / (tail.n + 1)
    return {
        "log_likelihood": reference_log_density(model.mixture_, x, slice(None)),
        "zone_log_likelihood": zone_ll(model.mixture_),
        "p_value": p,
        "log_p_value": np.where(in_tail, np.minimum(np.log(p), log_tail), np.log(p)),
        "zone_p_value": (1 + zone_count) / (n_ref + 1),
        "is_deviation": p <= model.target_fpr,
    }


def assert_same(got: dict, want: dict) -> None:
    for key in ("log_likelihood", "zone_log_likelihood", "log_p_value"):
        np.testing.assert_allclose(got[key], want[key], rtol=RTOL, atol=0, err_msg=key)
    for key in ("p_value", "zone_p_value", "is_deviation"):
        np.testing.assert_array_equal(got[key], want[key], err_msg=key)


@pytest.fixture(scope="module", params=[0, 1, 2])
def fitted(request):
    """Two floors' models at the app's settings, one at another range, and frames."""
    seed = request.param
    h = floor_frames(48, seed)
    app = {"trim": zone_trims_for_range(0.5), "norm_range": "trim"}
    models = [
        SurfaceModel(**app).fit(h[:30]),
        SurfaceModel(**app).fit(h[10:40]),
        SurfaceModel(trim=zone_trims_for_range(0.4), norm_range="trim").fit(h[:30]),
    ]
    wall = floor_frames(4, seed + 10, kind="wall", ahead_m=(0.1, 0.3))
    return models, np.concatenate([h[40:], wall])


def test_a_group_scores_each_model_as_the_plain_computation(fitted):
    models, queries = fitted
    group = ScoringGroup(models)
    # the two at the app's settings share their features and one pass; the third not
    assert [idx for idx, _ in group._passes()[1]] == [[0, 1], [2]]
    for i in range(len(queries)):  # one frame at a time, as on the robot
        got = group.score(queries[i : i + 1])
        for m, g in zip(models, got, strict=True):
            assert_same(g, reference_score(m, queries[i : i + 1]))
    # a batch too, and some frames are deviations (the tail is exercised)
    batch = group.score(queries)
    assert batch[0]["is_deviation"].sum() >= 3
    for m, g in zip(models, batch, strict=True):
        assert_same(g, reference_score(m, queries))


def test_a_model_that_shares_nothing_is_scored_on_its_own(fitted):
    models, queries = fitted
    peaks = PeakModel(window=trim_for_range(0.5)).fit(floor_frames(30, 5))
    group = ScoringGroup([peaks, models[0]])
    assert [idx for idx, _ in group._passes()[1]] == [[0], [1]]
    got = group.score(queries[:2])
    assert_same(got[1], reference_score(models[0], queries[:2]))
    for key, value in peaks.score(queries[:2]).items():
        np.testing.assert_array_equal(got[0][key], value, err_msg=key)


def test_a_refitted_model_is_scored_as_refitted():
    h = floor_frames(31, 7)
    queries = h[30:]
    m = SurfaceModel(trim=zone_trims_for_range(0.5), norm_range="trim")
    m.fit(h[:30])
    group = ScoringGroup(
        [SurfaceModel(trim=zone_trims_for_range(0.5), norm_range="trim").fit(h[:30]), m]
    )
    group.score(queries[:1])
    m.fit(floor_frames(30, 8))  # new learned arrays: the group must not keep the old ones
    assert_same(group.score(queries[:1])[1], reference_score(m, queries[:1]))


def test_a_model_whose_features_change_is_grouped_again(fitted):
    models, queries = fitted
    a = SurfaceModel(trim=zone_trims_for_range(0.5), norm_range="trim").fit(floor_frames(30, 9))
    group = ScoringGroup([models[0], a])
    assert [idx for idx, _ in group._passes()[1]] == [[0, 1]]
    a.set_params(sigma=3.0)  # its features are not the first model's any more
    assert [idx for idx, _ in group._passes()[1]] == [[0], [1]]
    assert_same(group.score(queries[:1])[1], reference_score(a, queries[:1]))
