"""The fast fitting and scoring choose and score exactly as the code before them.

``tests/detection/reference.py`` is the earlier code, verbatim (scikit-learn fits, each
fold model scoring on its own). Here both fit the same frames and score the same
queries: the component counts (full model and every fold model) must be equal, the
p-values (frame and zone) equal exactly, and the log-likelihoods, references and
criteria equal to ``RTOL`` (the two run the same arithmetic in a different order).
Queries are frames the models were not fitted on, so no score sits on a reference
score's exact value where rounding could decide the rank.
"""

from __future__ import annotations

import numpy as np
import pytest

from robot_app.detection import DistanceModel, SurfaceModel, zone_trims_for_range
from tests.conftest import synthetic_frames
from tests.detection.reference import ReferenceDistanceModel, ReferenceSurfaceModel
from tests.detection.sim_frames import floor_frames

RTOL = 1e-9  # measured: at most ~1e-13 relative
APP = {"trim": zone_trims_for_range(0.6), "norm_range": "trim"}  # what the application fits


def assert_close(a, b, err_msg: str = "") -> None:
    """Equal to ``RTOL`` of the larger of 1 and the largest magnitude (a standardised
    statistic crosses zero, where a relative comparison means nothing)."""
    b = np.asarray(b)
    scale = max(1.0, float(np.abs(b).max())) if b.size else 1.0
    np.testing.assert_allclose(a, b, rtol=RTOL, atol=RTOL * scale, err_msg=err_msg)


def assert_same(new, ref, queries) -> None:
    assert new.n_components_ == ref.n_components_
    np.testing.assert_array_equal(new.fold_components_, ref.fold_components_)
    np.testing.assert_array_equal(new.components_tried_, ref.components_tried_)
    np.testing.assert_array_equal(np.isnan(new.criterion_), np.isnan(ref.criterion_))
    assert_close(new.criterion_, ref.criterion_)
    assert_close(new.aic_, ref.aic_)
    for a, b in zip([new.mixture_, *new.fold_mixtures_], [ref.mixture_, *ref.fold_mixtures_]):
        np.testing.assert_allclose(a.weights, b.weights, rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(a.means, b.means, rtol=RTOL, atol=1e-12)
        np.testing.assert_allclose(a.variances, b.variances, rtol=RTOL)
    np.testing.assert_array_equal(new.calibration_fold_, ref.calibration_fold_)
    for name in (
        "calibration_statistic_",
        "calibration_log_likelihood_",
        "calibration_zone_log_likelihood_",
        "fold_zone_center_",
        "fold_zone_scale_",
    ):
        assert_close(getattr(new, name), getattr(ref, name), err_msg=name)
    s_new, s_ref = new.score(queries), ref.score(queries)
    # log_p_value is new since the reference (the budgeted decision's tail p-value)
    assert s_new.keys() - {"log_p_value"} == s_ref.keys()
    for key in ("p_value", "zone_p_value", "is_deviation"):
        np.testing.assert_array_equal(s_new[key], s_ref[key], err_msg=key)
    for key in ("log_likelihood", "zone_log_likelihood"):
        assert_close(s_new[key], s_ref[key], err_msg=key)
    np.testing.assert_array_equal(new.log_likelihood(queries), s_new["log_likelihood"])
    np.testing.assert_array_equal(new.zone_log_likelihood(queries), s_new["zone_log_likelihood"])


CASES = [
    *[({}, seed) for seed in (0, 1, 2)],
    *[(APP, seed) for seed in (0, 1, 2)],
    ({"selection": "bic", "frame_statistic": "joint"}, 0),
    ({"selection": "aic"}, 1),
    ({"conformal": "split", **APP}, 2),
]
# More draws of the same two settings: in the slow suite (seed 0 of each, and the three
# other settings at seeds 0-2, stay in the default one).
MORE_DRAWS = [(s, seed) for s, seed in CASES if s in ({}, APP) and seed > 0]


@pytest.mark.parametrize(
    ("settings", "seed"),
    [
        pytest.param(
            s,
            seed,
            id=f"{'app' if s.get('trim') else 'paper'}-"
            f"{'-'.join(f'{k}={v}' for k, v in s.items() if k not in APP)}-{seed}",
            marks=[pytest.mark.slow] if (s, seed) in MORE_DRAWS else [],
        )
        for s, seed in CASES
    ],
)
def test_same_as_the_reference_on_synthetic_frames(settings, seed):
    rng = np.random.default_rng(100 + seed)
    fit = synthetic_frames(30, rng, albedo_sd=0.3)
    q = np.concatenate(
        [synthetic_frames(10, rng), synthetic_frames(5, rng, bump_zone=3, bump_counts=2e4)]
    )
    kw = {"random_state": seed, "components": range(1, 6), **settings}
    assert_same(SurfaceModel(**kw).fit(fit), ReferenceSurfaceModel(**kw).fit(fit), q)


@pytest.mark.parametrize(  # seeds 1 and 2: more draws of the same, in the slow suite
    "seed", [0, pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow)]
)
def test_same_as_the_reference_on_the_real_captures(sweep, seed):
    h = sweep.histograms[4:]  # the first four captures touch the sensor (all-zero zone)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(h), 40, replace=False))
    rest = np.setdiff1d(np.arange(len(h)), pick)
    for kw in ({"random_state": seed}, {"random_state": seed, **APP}):
        assert_same(
            SurfaceModel(**kw).fit(h[pick]), ReferenceSurfaceModel(**kw).fit(h[pick]), h[rest]
        )


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_same_as_the_reference_for_the_distance_baseline(sweep, seed):
    d = sweep.distances_mm[4:].astype(np.float64)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(len(d), 60, replace=False))
    rest = np.setdiff1d(np.arange(len(d)), pick)
    kw = {"random_state": seed}
    assert_same(
        DistanceModel(**kw).fit(d[pick]), ReferenceDistanceModel(**kw).fit(d[pick]), d[rest]
    )


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n", [30, 120])
def test_same_as_the_reference_on_emulated_floors(seed, n):
    frames = floor_frames(n + 20, 40 + seed)
    for kw in ({"random_state": seed}, {"random_state": seed, **APP}):
        new = SurfaceModel(**kw).fit(frames[:n])
        assert_same(new, ReferenceSurfaceModel(**kw).fit(frames[:n]), frames[n:])


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_same_as_the_reference_on_emulated_floors_at_240_frames(seed):
    frames = floor_frames(260, 50 + seed, material="wood")
    kw = {"random_state": seed, **APP}
    new = SurfaceModel(**kw).fit(frames[:240])
    assert_same(new, ReferenceSurfaceModel(**kw).fit(frames[:240]), frames[240:])
