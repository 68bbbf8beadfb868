"""Detection metrics: AUROC and detection rate at a false-positive budget."""

from __future__ import annotations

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
