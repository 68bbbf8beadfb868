"""The paper's experiments on a ``Dataset``: each function returns plain JSON-able dicts.

Scores are ``-log_likelihood`` (larger = more deviation). Every model is fitted like the
paper's: on the dataset's ``fit`` split (the planar frames reserved for it; 15 per surface
in the forward set), components chosen by AIC (``paper_model``), scikit-learn's EM.
Test frames are the ``test`` split: the held-out planar frames and every deviation frame.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers.errors import ModelError
from drivers.tmf8820.zones import zone_rows_cols
from robot_app.detection import DistanceModel, PeakModel, SurfaceModel
from robot_app.detection.detector import MixtureDetector
from robot_app.evaluation.datasets import Dataset
from robot_app.evaluation.metrics import (
    auroc,
    cliff_range,
    column_accuracy,
    column_of_azimuth,
    detection_rate_by_distance,
    roc_points,
)
from robot_app.evaluation.pool import n_workers, process_pool

log = logging.getLogger(__name__)

METHODS = ("histogram", "peaks", "distances")
MODEL_CLASSES = {"histogram": SurfaceModel, "peaks": PeakModel, "distances": DistanceModel}
ABLATIONS = (
    ("base", {}),
    ("no_ambient", {"ambient": False}),
    ("no_normalisation", {"normalize": False}),
    ("no_norm_no_ambient", {"ambient": False, "normalize": False}),
    ("one_component", {"components": [1]}),
    ("none_of_them", {"ambient": False, "normalize": False, "components": [1]}),
)
SPANNING_OBJECTS = ("wall", "chair")  # wider than a column: no column to find
UNDER_5_PERCENT = float(np.nextafter(0.05, 0.0))  # the paper's "< 5%", strictly
DISTANCE_EDGES_M = np.round(np.arange(0.10, 0.801, 0.10), 2)


def paper_model(method: str, **overrides) -> MixtureDetector:
    """A model with the paper's settings: the package defaults, and ``selection="aic"``
    where the class has a ``selection`` parameter (components chosen by AIC, Eq. 4)."""
    cls = MODEL_CLASSES[method]
    kwargs = dict(overrides)
    if "selection" in cls().get_params():
        kwargs.setdefault("selection", "aic")
    return cls(**kwargs)


def method_input(ds: Dataset, method: str) -> np.ndarray:
    return ds.distances_mm if method == "distances" else ds.histograms


@dataclass(frozen=True)
class Fitted:
    """One method fitted on a dataset's fit split and scored on its test split."""

    method: str
    model: MixtureDetector
    test: Dataset
    score: np.ndarray  # (n_test,) -log-likelihood
    zone_probability: np.ndarray  # (n_test, zones)
    is_deviation: np.ndarray  # (n_test,) the calibrated threshold's decision


def _require_split(ds: Dataset) -> tuple[np.ndarray, np.ndarray]:
    fit = (ds.split == "fit") & ds.planar
    test = ds.split == "test"
    if fit.sum() < 2:
        raise ModelError(f"{ds.source}: needs at least 2 planar frames in the fit split")
    if not (test & ds.planar).any() or not (test & ~ds.planar).any():
        raise ModelError(
            f"{ds.source}: the test split needs planar and deviation frames "
            f"(has {int((test & ds.planar).sum())} planar, {int((test & ~ds.planar).sum())} "
            "deviation)"
        )
    return fit, test


def fit_methods(ds: Dataset, methods=METHODS) -> dict[str, Fitted]:
    """Fit every method on the fit split; score the test split."""
    fit, test = _require_split(ds)
    train, held = ds.subset(fit), ds.subset(test)
    out = {}
    for m in methods:
        model = paper_model(m).fit(method_input(train, m))
        s = model.score(method_input(held, m))
        out[m] = Fitted(
            m,
            model,
            held,
            -s["log_likelihood"],
            s["zone_deviation_probability"],
            s["is_deviation"],
        )
    return out


def auroc_table(fitted: dict[str, Fitted]) -> dict:
    """Table I: overall and per-object AUROC of each method."""
    out: dict = {"auroc": {}, "per_object": {}, "n_components": {}}
    for m, f in fitted.items():
        planar = f.score[f.test.planar]
        out["auroc"][m] = auroc(planar, f.score[~f.test.planar])
        out["per_object"][m] = {
            obj: auroc(planar, f.score[f.test.object == obj])
            for obj in sorted(set(f.test.object[~f.test.planar]))
        }
        out["n_components"][m] = int(f.model.n_components_)
    return out


def roc_curves(fitted: dict[str, Fitted]) -> dict:
    return {
        m: roc_points(f.score[f.test.planar], f.score[~f.test.planar]) for m, f in fitted.items()
    }


def calibrated_fpr(fitted: dict[str, Fitted]) -> dict:
    """Beyond the paper: what ``is_deviation`` (the conformal threshold at ``target_fpr``)
    does on the held-out planar frames, and how many deviations it catches."""
    out = {}
    for m, f in fitted.items():
        planar = f.test.planar
        out[m] = {
            "target_fpr": float(f.model.target_fpr),
            "fpr": float(f.is_deviation[planar].mean()),
            "n_planar": int(planar.sum()),
            "tpr": float(f.is_deviation[~planar].mean()),
            "n_calibration": int(f.model.n_frames_),
        }
    return out


def detection_vs_distance(fitted: dict[str, Fitted], edges_m=DISTANCE_EDGES_M) -> dict:
    """Fig. 8: detection rate by distance at the threshold with < 5% test false positives."""
    out = {}
    for m, f in fitted.items():
        dev = ~f.test.planar & np.isfinite(f.test.distance_m)
        out[m] = detection_rate_by_distance(
            f.score[f.test.planar], f.score[dev], f.test.distance_m[dev], edges_m, UNDER_5_PERCENT
        )
    return out


def localisation(fitted: dict[str, Fitted], roll_deg: float) -> dict:
    """Beyond the paper: does the column of the most deviant zone hold the object?

    Per zone, the deviation probability; ties (it saturates at ``n/(n+1)``) are broken by
    the zone's log-likelihood (lower = more deviant). Objects wider than a column
    (``SPANNING_OBJECTS``) are left out. Reported on every test object frame and on those
    the calibrated threshold flags.
    """
    _, cols = zone_rows_cols(roll_deg)
    out = {}
    for m, f in fitted.items():
        sel = (
            ~f.test.planar
            & np.isfinite(f.test.azimuth_deg)
            & ~np.isin(f.test.object, SPANNING_OBJECTS)
        )
        if not sel.any():
            return {}
        zll = f.model.zone_log_likelihood(method_input(f.test.subset(sel), m))
        z = -zll / (1.0 + np.abs(zll))  # in (-1, 1), increasing with deviation
        key = f.zone_probability[sel] + 1e-6 * z  # probabilities differ by >= 1/(n+1)
        truth = column_of_azimuth(f.test.azimuth_deg[sel], roll_deg)
        res = column_accuracy(key, truth, cols)
        flagged = f.is_deviation[sel]
        res["flagged"] = (
            column_accuracy(key[flagged], truth[flagged], cols) if flagged.any() else None
        )
        out[m] = res
    return out


def per_surface(ds: Dataset, all_fitted: Fitted | None = None) -> dict:
    """Table II for the histogram method: per test surface, fit on All / Test only / All but
    test. ``all_fitted``: the histogram model already fitted on every surface."""
    fit, test = _require_split(ds)
    surfaces = sorted(set(ds.surface[fit]))
    if all_fitted is None:
        all_fitted = fit_methods(ds, ("histogram",))["histogram"]
    out: dict = {}
    for s in surfaces:
        held = test & (ds.surface == s)
        h = ds.subset(held)
        row = {}
        on_s = all_fitted.test.surface == s
        sc = all_fitted.score[on_s]
        row["all"] = auroc(sc[all_fitted.test.planar[on_s]], sc[~all_fitted.test.planar[on_s]])
        for name, train in (
            ("test_only", fit & (ds.surface == s)),
            ("all_but_test", fit & (ds.surface != s)),
        ):
            if train.sum() < 2:
                row[name] = float("nan")
                continue
            model = paper_model("histogram").fit(ds.histograms[train])
            score = -model.log_likelihood(h.histograms)
            row[name] = auroc(score[h.planar], score[~h.planar])
        row["n_fit"] = {
            "all": int(fit.sum()),
            "test_only": int((fit & (ds.surface == s)).sum()),
            "all_but_test": int((fit & (ds.surface != s)).sum()),
        }
        out[s] = row
    keys = ("all", "test_only", "all_but_test")
    out["average"] = {k: float(np.nanmean([out[s][k] for s in surfaces])) for k in keys}
    return out


def ablation(ds: Dataset) -> dict:
    """Table III: the histogram method without each part."""
    fit, test = _require_split(ds)
    h = ds.subset(test)
    out = {}
    for name, kw in ABLATIONS:
        model = paper_model("histogram", **kw).fit(ds.histograms[fit])
        score = -model.log_likelihood(h.histograms)
        out[name] = {"auroc": auroc(score[h.planar], score[~h.planar]), **_kw_json(kw)}
    return out


def _kw_json(kw: dict) -> dict:
    return {
        "params": {k: list(v) if isinstance(v, list | tuple | range) else v for k, v in kw.items()}
    }


def cliff_ranges(fitted: dict[str, Fitted]) -> dict:
    """Sec. V-D: the largest distance at which each method detects every cliff."""
    out = {}
    for m, f in fitted.items():
        c = f.test.object == "cliff"
        if not c.any():
            return {}
        out[m] = cliff_range(f.score[f.test.planar], f.score[c], f.test.distance_m[c])
    return out


# -- AUROC against the number of fitting samples (Fig. 9), in a process pool ------------
_POOL: dict = {}


def _pool_init(by_surface: list[np.ndarray], test_h: np.ndarray, test_planar: np.ndarray):
    # small fits warn that is_deviation cannot fire; that is expected here
    logging.getLogger("robot_app.detection").setLevel(logging.ERROR)
    _POOL.update(by_surface=by_surface, test_h=test_h, test_planar=test_planar)
    _POOL["likelihood_only"] = likelihood_only_params()


def likelihood_only_params() -> dict:
    """Settings for a model whose log-likelihoods alone are used (the curve scores AUROC on
    them, never ``is_deviation``): split conformal calibration where the model has it, one
    extra selection on half the frames instead of one per fold (a forward fit of 75
    frames: ~0.1 s more instead of ~0.3 s). The likelihoods come from the model selected
    and fitted on all frames either way; only the cap on the component count follows the
    calibration (half the frames instead of four fifths, which matters below 30 frames)."""
    params = MODEL_CLASSES["histogram"]().get_params()
    return {"conformal": "split"} if "conformal" in params else {}


def _one_repeat(task: tuple[int, int, int]) -> float:
    n, r, seed = task
    rng = np.random.default_rng([seed, n, r])
    picks = [h[rng.choice(h.shape[0], n, replace=False)] for h in _POOL["by_surface"]]
    model = paper_model("histogram", random_state=r, **_POOL["likelihood_only"])
    model.fit(np.concatenate(picks))
    score = -model.log_likelihood(_POOL["test_h"])
    planar = _POOL["test_planar"]
    return auroc(score[planar], score[~planar])


def fit_samples_curve(
    ds: Dataset,
    per_surface_counts: list[int] | None = None,
    repeats: int = 100,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """AUROC of the histogram method against the number of fitting frames: for each count
    per surface, ``repeats`` random draws (evenly from every surface's fit split) and EM
    seeds, the same test split. Returns per count ``mean``, ``min``, ``max``, and the
    model settings beyond the paper's (``likelihood_only_params``)."""
    fit, test = _require_split(ds)
    surfaces = sorted(set(ds.surface[fit]))
    by_surface = [ds.histograms[fit & (ds.surface == s)] for s in surfaces]
    most = min(h.shape[0] for h in by_surface)
    # at least 4 frames: with fewer, a calibration fold model (out-of-fold or split
    # conformal) would be fitted on a single frame, which the detector refuses
    least = max(1, math.ceil(4 / len(surfaces)))
    if per_surface_counts is None:
        per_surface_counts = sorted({least, 2, 3, 5, 8, 10, 12, most} & set(range(least, most + 1)))
    counts = [n for n in per_surface_counts if least <= n <= most]
    tasks = [(n, r, seed) for n in counts for r in range(repeats)]
    h = ds.subset(test)
    args = (by_surface, h.histograms, h.planar)
    workers = n_workers(workers)
    results: list[float] = []
    if workers <= 1:
        _pool_init(*args)
        for t in tasks:
            results.append(_one_repeat(t))
            if progress:
                progress(len(results), len(tasks))
    else:
        with process_pool(workers, _pool_init, args) as pool:
            for a in pool.map(_one_repeat, tasks, chunksize=max(1, len(tasks) // (8 * workers))):
                results.append(a)
                if progress:
                    progress(len(results), len(tasks))
    res = np.array(results).reshape(len(counts), repeats) if tasks else np.zeros((0, repeats))
    return {
        "per_surface": counts,
        "total": [n * len(surfaces) for n in counts],
        "repeats": repeats,
        "model_params": likelihood_only_params(),
        "mean": res.mean(axis=1).tolist(),
        "min": res.min(axis=1).tolist(),
        "max": res.max(axis=1).tolist(),
    }
