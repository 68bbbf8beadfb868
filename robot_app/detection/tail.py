"""Conformal p-values below ``1/(n+1)``: an exponential model of the statistic's lower tail.

A conformal p-value ranks a query's statistic among ``n`` reference statistics, so it is
never below ``1/(n+1)`` (1/31 with the paper's 30 frames). A sequential test over the
frames of a drive needs more than that to react within a frame or two at a budget of one
false stop an hour (three sensors at 4 Hz: 43,200 frames an hour). Here the empirical
p-value is kept in the body of the reference distribution and replaced, in its lower
tail, by a peaks-over-threshold model.

The model (stated, and checked by the calibration's validation stretch): below the
``m``-th lowest reference statistic ``u`` the statistic's distribution under the floor
model has an exponential tail,

    P(S <= s) = (m / n) * exp((s - u) / beta)        for s < u.

The frame statistic is a (standardised, least-over-zones) log-likelihood of near-Gaussian
features: minus twice a Gaussian log-likelihood is chi-square distributed, whose upper
tail is exponential to first order, and the least of nine zones keeps that tail. ``beta``
is the maximum-likelihood scale of the ``m - 1`` exceedances ``u - s_i``, taken at its
one-sided upper confidence bound (``confidence``; a larger scale gives larger, more
cautious p-values) because ``m`` is small.

For a cross-conformal model the query has one statistic per fold model; each is set
against the pooled tail and the fold-size weighted mean of their tail probabilities is the
p-value, as the conformal p-value is a fold-size weighted mean of ranks. Everything is in
logs: a frame with an object in view has a p-value far below the smallest double.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

TAIL_FRACTION = 0.25  # the lowest quarter of the reference statistics is the tail
MIN_TAIL = 6  # at least this many reference statistics in the tail (u is the 6th lowest)
CONFIDENCE = 0.9  # one-sided upper confidence bound on the tail's scale


@dataclass(frozen=True)
class ExponentialTail:
    """The fitted tail: threshold ``u``, scale ``beta``, and ``log(m / n)``."""

    u: float
    beta: float
    log_mass: float
    m: int
    n: int

    def log_cdf(self, s: np.ndarray) -> np.ndarray:
        """``log P(S <= s)`` in the tail; ``log(m/n)`` at or above ``u``."""
        s = np.asarray(s, dtype=np.float64)
        return self.log_mass + np.minimum(s - self.u, 0.0) / self.beta


def fit_tail(
    reference: np.ndarray,
    *,
    fraction: float = TAIL_FRACTION,
    min_tail: int = MIN_TAIL,
    confidence: float = CONFIDENCE,
) -> ExponentialTail | None:
    """Fit the lower tail of ``reference (n,)`` statistics; None when there are fewer than
    ``min_tail`` of them (the empirical p-value is then all there is)."""
    r = np.sort(np.asarray(reference, dtype=np.float64).ravel())
    r = r[np.isfinite(r)]
    n = r.size
    m = max(int(min_tail), math.ceil(fraction * n))
    if n < min_tail or m > n:
        return None
    u = float(r[m - 1])
    exceed = u - r[: m - 1]
    total = float(exceed.sum())
    # upper confidence bound: 2 * sum / beta ~ chi-square(2 (m - 1))
    from scipy.stats import chi2  # scipy is imported only when a model is fitted or loaded

    lower_q = float(chi2.ppf(1.0 - confidence, 2 * (m - 1)))
    beta = 2.0 * total / lower_q if lower_q > 0 else 0.0
    # identical references (a degenerate floor): a scale of the statistics' own size
    floor = 1e-3 * max(1.0, abs(u), float(np.ptp(r)))
    return ExponentialTail(u=u, beta=max(beta, floor), log_mass=math.log(m / n), m=m, n=n)


def log_p_values(
    conformal_p: np.ndarray,
    fold_statistics: np.ndarray,
    fold_weights: np.ndarray,
    tail: ExponentialTail | None,
) -> np.ndarray:
    """``(n,)`` natural-log p-values: the conformal p-value in the body, the tail model
    below it.

    ``conformal_p (n,)``; ``fold_statistics (n, K)``: the query's statistic under each
    fold model; ``fold_weights (K,)``: each fold's share of the reference frames. Where
    the conformal p-value is at most ``(m + 1) / (n + 1)`` (the query is among the
    tail's references or beyond them) the tail's p-value is used when smaller.
    """
    p = np.asarray(conformal_p, dtype=np.float64)
    logp = np.log(p)
    if tail is None:
        return logp
    in_tail = p <= (tail.m + 1.0) / (tail.n + 1.0)
    if not in_tail.any():  # (most frames on the robot: the tail is not computed at all)
        return logp
    w = np.asarray(fold_weights, dtype=np.float64)
    lc = tail.log_cdf(np.asarray(fold_statistics, dtype=np.float64)) + np.log(w)[None, :]
    top = lc.max(axis=1, keepdims=True)
    log_tail = (top + np.log(np.exp(lc - top).sum(axis=1, keepdims=True)))[:, 0]
    return np.where(in_tail, np.minimum(logp, log_tail), logp)
