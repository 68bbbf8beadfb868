"""``evaluate(dataset)``: every experiment the dataset's labels allow, as one dict.

The dict is one section of ``metrics.json`` (keyed by the dataset's kind there):
``auroc``/``per_object``/``n_components`` (Table I), ``roc``, ``calibrated`` (the
threshold ``is_deviation`` sets), ``detection_vs_distance`` (when deviations have a
distance), ``cliff`` (cliff frames), ``localisation`` (objects with a bearing),
``per_surface`` (Table II, several surfaces), ``ablation`` (Table III), ``fit_samples``
(the AUROC-vs-fitting-frames curve), and ``timing_s`` per stage.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from robot_app.evaluation import study
from robot_app.evaluation.datasets import Dataset

Progress = Callable[[str, int, int], None]
CURVE_COUNTS = (1, 2, 3, 5, 10, 15)  # frames per surface for the fitting-samples curve


def evaluate(
    ds: Dataset,
    *,
    repeats: int = 100,
    workers: int | None = None,
    seed: int = 0,
    progress: Progress | None = None,
) -> dict:
    """Every experiment the dataset allows (see the module docstring).

    BLAS and OpenMP are held to one thread meanwhile: the mixtures are small, and on two
    shared cores their threads made a fit about 4x slower (1.1-1.2 s vs 0.27-0.33 s for
    75 forward frames, measured under load). The pool's workers do the same.
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(1):
        return _evaluate(ds, repeats=repeats, workers=workers, seed=seed, progress=progress)


def _evaluate(
    ds: Dataset,
    *,
    repeats: int,
    workers: int | None,
    seed: int,
    progress: Progress | None,
) -> dict:
    def tick(stage: str, done: int = 1, total: int = 1) -> None:
        if progress:
            progress(f"{ds.kind}: {stage}", done, total)

    timing: dict[str, float] = {}
    t = time.perf_counter()
    sec: dict = {
        "kind": ds.kind,
        "source": ds.source,
        "n_frames": len(ds),
        "n_fit": int(((ds.split == "fit") & ds.planar).sum()),
        "n_test_planar": int(((ds.split == "test") & ds.planar).sum()),
        "n_test_deviation": int(((ds.split == "test") & ~ds.planar).sum()),
        "meta": ds.meta,
    }
    tick("fit methods", 0)
    fitted = study.fit_methods(ds)
    sec.update(study.auroc_table(fitted))
    sec["roc"] = study.roc_curves(fitted)
    sec["calibrated"] = study.calibrated_fpr(fitted)
    test = fitted["histogram"].test
    if (test.object == "cliff").any():
        sec["cliff"] = study.cliff_ranges(fitted)
    elif np.isfinite(test.distance_m[~test.planar]).any() and ds.kind != "topdown":
        sec["detection_vs_distance"] = study.detection_vs_distance(fitted)
    loc = study.localisation(fitted, ds.roll_deg)
    if loc:
        sec["localisation"] = loc
    timing["table1"] = time.perf_counter() - t
    tick("fit methods")
    if len(set(ds.surface[(ds.split == "fit") & ds.planar])) > 1:
        t = time.perf_counter()
        tick("per surface", 0)
        sec["per_surface"] = study.per_surface(ds, fitted["histogram"])
        timing["table2"] = time.perf_counter() - t
        tick("per surface")
    t = time.perf_counter()
    tick("ablation", 0)
    sec["ablation"] = study.ablation(ds)
    timing["table3"] = time.perf_counter() - t
    tick("ablation")
    if repeats > 0:
        t = time.perf_counter()
        sec["fit_samples"] = study.fit_samples_curve(
            ds,
            list(CURVE_COUNTS),
            repeats=repeats,
            seed=seed,
            workers=workers,
            progress=lambda d, n: tick("fitting-samples curve", d, n),
        )
        timing["fit_samples"] = time.perf_counter() - t
    sec["timing_s"] = timing
    return sec
