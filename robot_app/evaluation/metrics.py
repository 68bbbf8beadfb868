"""Detection metrics: AUROC and detection rate at a false-positive budget."""

from __future__ import annotations

import itertools

import numpy as np
from sklearn.metrics import roc_auc_score


def auroc(planar_scores: np.ndarray, deviation_scores: np.ndarray) -> float:
    """Area under the ROC curve; scores are "more deviation" when larger."""
    planar = np.asarray(planar_scores, dtype=np.float64)
    dev = np.asarray(deviation_scores, dtype=np.float64)
    if planar.size == 0 or dev.size == 0:
        raise ValueError("AUROC needs at least one planar and one deviation score")
    y = np.r_[np.zeros(planar.size), np.ones(dev.size)]
    return float(roc_auc_score(y, np.r_[planar, dev]))


def threshold_at_fpr(planar_scores: np.ndarray, max_fpr: float) -> float:
    """The lowest threshold ``t`` with ``mean(planar > t) <= max_fpr``."""
    planar = np.sort(np.asarray(planar_scores, dtype=np.float64))
    allowed = int(np.floor(max_fpr * planar.size))  # planar frames allowed above t
    return float(planar[planar.size - 1 - allowed]) if allowed < planar.size else -np.inf


def roc_points(planar_scores: np.ndarray, deviation_scores: np.ndarray) -> dict[str, list]:
    """The ROC curve: ``{"fpr": [...], "tpr": [...]}`` from (0, 0) to (1, 1)."""
    from sklearn.metrics import roc_curve

    planar = np.asarray(planar_scores, dtype=np.float64)
    dev = np.asarray(deviation_scores, dtype=np.float64)
    y = np.r_[np.zeros(planar.size), np.ones(dev.size)]
    fpr, tpr, _ = roc_curve(y, np.r_[planar, dev], drop_intermediate=True)
    return {"fpr": fpr.tolist(), "tpr": tpr.tolist()}


def detection_rate_by_distance(
    planar_scores: np.ndarray,
    deviation_scores: np.ndarray,
    distance_m: np.ndarray,
    edges_m: np.ndarray,
    max_fpr: float = 0.05,
) -> dict[str, list]:
    """Share of deviation frames detected per distance bin at the threshold that keeps the
    false-positive rate on ``planar_scores`` at or below ``max_fpr`` (the paper's Fig. 8).

    Bin ``i`` holds ``edges_m[i] <= d < edges_m[i + 1]``. Returns ``edges_m``, per bin
    ``rate`` (NaN for an empty bin) and ``n``, the ``threshold`` and its ``fpr``.
    """
    planar = np.asarray(planar_scores, dtype=np.float64)
    dev = np.asarray(deviation_scores, dtype=np.float64)
    d = np.asarray(distance_m, dtype=np.float64)
    edges = np.asarray(edges_m, dtype=np.float64)
    if dev.shape != d.shape:
        raise ValueError(f"{dev.size} deviation scores but {d.size} distances")
    t = threshold_at_fpr(planar, max_fpr)
    hit = dev > t
    rate, n = [], []
    for lo, hi in itertools.pairwise(edges):
        sel = (d >= lo) & (d < hi)
        n.append(int(sel.sum()))
        rate.append(float(hit[sel].mean()) if sel.any() else float("nan"))
    return {
        "edges_m": edges.tolist(),
        "rate": rate,
        "n": n,
        "threshold": t,
        "fpr": float(np.mean(planar > t)),
    }


def cliff_range(
    planar_scores: np.ndarray, cliff_scores: np.ndarray, distance_m: np.ndarray
) -> dict:
    """How far ahead every cliff is detected with no false positive (the paper's Sec. V-D).

    The threshold is the highest planar score, so no planar frame is above it. At each
    distance, ``rate`` is the share of cliff frames above it. ``range_m``: the largest
    distance ``d`` such that every cliff at every distance up to ``d`` is detected (0 if
    the nearest one is already missed); ``beyond_m``: the nearest distance from which no
    cliff at all is detected (NaN if there is none).
    """
    planar = np.asarray(planar_scores, dtype=np.float64)
    cliff = np.asarray(cliff_scores, dtype=np.float64)
    d = np.asarray(distance_m, dtype=np.float64)
    if planar.size == 0 or cliff.size == 0:
        raise ValueError("cliff_range needs planar and cliff scores")
    t = float(planar.max())
    dists = np.unique(d)
    rate = np.array([np.mean(cliff[d == x] > t) for x in dists])
    full = rate == 1.0
    n_ok = int(np.argmin(full)) if not full.all() else full.size
    range_m = float(dists[n_ok - 1]) if n_ok else 0.0
    none = np.flatnonzero([np.all(rate[i:] == 0.0) for i in range(rate.size)])
    beyond = float(dists[none[0]]) if none.size else float("nan")
    return {
        "distances_m": dists.tolist(),
        "rate": rate.tolist(),
        "threshold": t,
        "range_m": range_m,
        "beyond_m": beyond,
    }


def column_accuracy(
    zone_scores: np.ndarray, true_column: np.ndarray, zone_columns: np.ndarray
) -> dict:
    """How often the zone scores point at the object's column.

    ``zone_scores (n, zones)``: larger = more deviation; a column's score is its zones'
    highest. ``true_column (n,)``; ``zone_columns (zones,)`` from
    ``drivers.tmf8820.zones.zone_rows_cols``. Returns ``accuracy``, ``n``, the per-column
    ``confusion`` (rows: true, columns: predicted) and the majority-column baseline.
    """
    s = np.asarray(zone_scores, dtype=np.float64)
    truth = np.asarray(true_column, dtype=int)
    cols = np.asarray(zone_columns, dtype=int)
    n_cols = int(cols.max()) + 1
    col_score = np.stack([s[:, cols == c].max(axis=1) for c in range(n_cols)], axis=1)
    pred = np.argmax(col_score, axis=1)
    conf = np.zeros((n_cols, n_cols), dtype=int)
    np.add.at(conf, (truth, pred), 1)
    majority = float(np.bincount(truth, minlength=n_cols).max() / max(truth.size, 1))
    return {
        "accuracy": float(np.mean(pred == truth)) if truth.size else float("nan"),
        "n": int(truth.size),
        "confusion": conf.tolist(),
        "majority_baseline": majority,
    }


def column_of_azimuth(azimuth_deg: np.ndarray, roll_deg: float = 0.0) -> np.ndarray:
    """The column (0 = left looking out) whose zones' mean bearing is nearest ``azimuth_deg``
    (left +), for a mount rolled by ``roll_deg`` (a multiple of 90), from the one zone
    table. At roll 0 the columns' boundaries are then at +-5.4 deg (the zones' own are at
    +-4.8)."""
    from drivers.tmf8820.zones import zone_centres_deg, zone_rows_cols

    _, cols = zone_rows_cols(roll_deg)
    az_zone = zone_centres_deg(roll_deg)[:, 0]
    centres = np.array([az_zone[cols == c].mean() for c in range(int(cols.max()) + 1)])
    az = np.asarray(azimuth_deg, dtype=np.float64)
    return np.argmin(np.abs(az[:, None] - centres[None, :]), axis=1)
