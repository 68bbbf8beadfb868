"""scikit-learn's spherical ``GaussianMixture`` fit, re-done in plain numpy for small data.

A calibration makes ~100 fits of tens to a few hundred frames; scikit-learn spends most
of each in estimator machinery (validation, array-API dispatch, a ``KMeans`` object),
not arithmetic. This module runs the same algorithm step for step with the same random
draws: k-means++ seeding (``2 + int(log c)`` local trials) and Lloyd iterations on the
centred data (``KMeans(n_clusters=c, n_init=1)``, its tolerance ``1e-4`` times the
mean feature variance, at most 300 iterations), responsibilities from the labels, then
EM (``tol=1e-3`` on the mean log-likelihood, ``10 * eps`` added to each component's
weight, ``reg_covar`` added to each variance), one ``RandomState(random_state)``
threading through ``n_init`` restarts.

The seeding and EM are scikit-learn's numpy operations in scikit-learn's order, so with
scikit-learn 1.9 the fits are the same bit for bit (tested:
``tests/detection/test_em.py``; other versions order a sum differently: the same to
rounding). Lloyd's iterations are compiled code there, so here only the discrete
decisions are trusted, each with a margin far above rounding: which centre each frame is
nearest and whether the centres' shift is within the tolerance (and, in EM, whether the
change of likelihood is). Where one is too close to call, or a cluster empties (which
scikit-learn repairs by relocation), ``fit`` returns ``None`` and the caller runs
scikit-learn itself.

``Subset`` holds one training set with what every count fitted on it shares (the
centred copy, squared norms, squares), so a sweep over counts computes them once.
"""

from __future__ import annotations

import math
import threading

import numpy as np

_KMEANS_TOL = 1e-4  # KMeans(tol=...) default
_KMEANS_MAX_ITER = 300
_EM_TOL = 1e-3  # GaussianMixture(tol=...) default
_EPS10 = 10.0 * float(np.finfo(np.float64).eps)
_LOG_2PI = math.log(2.0 * math.pi)
# A decision is trusted when its margin exceeds this many times the magnitude whose
# rounding could move it (rounding is ~1e-16 of it; 1e-9 leaves seven orders to spare).
_MARGIN = 1e-9
_LOCAL = threading.local()  # one RandomState per thread, re-seeded for every fit


def _random_state(seed: int) -> np.random.RandomState:
    """``np.random.RandomState(seed)``: the same stream, without making a generator
    (making one draws OS entropy first, ~50x the cost of re-seeding one)."""
    rs = getattr(_LOCAL, "rs", None)
    if rs is None:
        rs = _LOCAL.rs = np.random.RandomState(0)
    rs.seed(seed)
    return rs


class Subset:
    """One training set ``x (n, k)`` (float64, finite) and what its fits share."""

    def __init__(self, x: np.ndarray) -> None:
        x = np.ascontiguousarray(x, dtype=np.float64)
        self.x = x
        self.n, self.k = x.shape
        self.xx = x * x
        self.norms = np.einsum("ij,ij->i", x, x)
        self._centred: tuple[np.ndarray, np.ndarray, float] | None = None

    def centred(self) -> tuple[np.ndarray, np.ndarray, float]:
        """What KMeans works on: ``(x - mean, its squared row norms, tolerance)``."""
        if self._centred is None:
            tol = float(np.mean(np.var(self.x, axis=0)) * _KMEANS_TOL)
            xc = self.x - self.x.mean(axis=0)
            self._centred = (xc, np.einsum("ij,ij->i", xc, xc), tol)
        return self._centred


class FitResult:
    """``weights (c,)``, ``means (c, k)``, ``variances (c,)`` and whether EM converged."""

    __slots__ = ("converged", "means", "variances", "weights")

    def __init__(self, weights, means, variances, converged: bool) -> None:
        self.weights, self.means, self.variances = weights, means, variances
        self.converged = converged


def fit(
    data: Subset,
    n_components: int,
    *,
    random_state: int,
    reg_covar: float,
    n_init: int,
    max_iter: int,
) -> FitResult | None:
    """``GaussianMixture(n_components, covariance_type="spherical", ...).fit`` on
    ``data``, or ``None`` where a decision is too close to call (run scikit-learn)."""
    rs = _random_state(random_state)
    best, best_lb = None, -np.inf
    for _ in range(n_init):
        labels = _kmeans(data, n_components, rs)
        if labels is None:
            return None
        out = _em(data, labels, n_components, reg_covar, max_iter)
        if out is None:
            return None
        result, lb = out
        if best is not None and _close(lb, best_lb, 1.0 + abs(lb)):
            return None
        if lb > best_lb or best_lb == -np.inf:
            best, best_lb = result, lb
    return best


def _close(a: float, b: float, scale: float) -> bool:
    return abs(a - b) <= _MARGIN * scale


# -- k-means ------------------------------------------------------------------------
def _kmeans(data: Subset, c: int, rs: np.random.RandomState) -> np.ndarray | None:
    """``KMeans(n_clusters=c, n_init=1, random_state=rs).fit(x).labels_``, or None."""
    xc, norms, tol = data.centred()
    n = data.n
    if n < c:
        return None
    scale = float(norms.max())
    centres = _kmeans_plusplus(xc, norms, c, rs)
    labels_old = np.full(n, -1, dtype=np.int64)
    strict = False
    for _ in range(_KMEANS_MAX_ITER):
        labels = _nearest(xc, centres, norms)
        if labels is None:
            return None
        counts = np.bincount(labels, minlength=c)
        if (counts == 0).any():  # scikit-learn relocates empty clusters: let it
            return None
        onehot = np.zeros((n, c))
        onehot[np.arange(n), labels] = 1.0
        new = (onehot.T @ xc) * (1.0 / counts)[:, None]
        shift = float(((new - centres) ** 2).sum())
        centres = new
        if np.array_equal(labels, labels_old):
            strict = True
            break
        if abs(shift - tol) <= _MARGIN * tol + 1e-12 * scale:
            return None
        if shift <= tol:
            break
        labels_old = labels
    if not strict:
        labels = _nearest(xc, centres, norms)
    return labels


def _kmeans_plusplus(
    xc: np.ndarray, norms: np.ndarray, c: int, rs: np.random.RandomState
) -> np.ndarray:
    """scikit-learn's greedy k-means++ seeding, the same numpy operations in the same
    order (so bit for bit the same seeds: two candidates can tie exactly in theory, and
    then rounding decides, the same way here)."""
    n = xc.shape[0]
    w = np.ones(n)
    trials = 2 + int(np.log(c))
    centres = np.empty((c, xc.shape[1]))
    centres[0] = xc[_choice(rs, w / w.sum())]
    closest = _sq_dist(centres[0, np.newaxis], xc, norms)
    pot = closest @ w
    for j in range(1, c):
        rand = rs.uniform(size=trials) * pot
        ids = np.searchsorted(np.cumsum(w * closest), rand)
        np.clip(ids, None, closest.size - 1, out=ids)
        dist = _sq_dist(xc[ids], xc, norms)
        np.minimum(closest, dist, out=dist)
        pots = dist @ w.reshape(-1, 1)
        b = np.argmin(pots)
        pot = pots[b]
        closest = dist[b]
        centres[j] = xc[ids[b]]
    return centres


def _choice(rs: np.random.RandomState, p: np.ndarray) -> int:
    """``rs.choice(len(p), p=p)`` without its checks of ``p``: the same draw."""
    cdf = p.cumsum()
    cdf /= cdf[-1]
    return int(cdf.searchsorted(rs.random_sample(), side="right"))


def _sq_dist(a: np.ndarray, xc: np.ndarray, norms: np.ndarray) -> np.ndarray:
    """scikit-learn's ``_euclidean_distances(a, xc, Y_norm_squared=norms, squared=True)``."""
    d = -2 * (a @ xc.T)
    d += np.einsum("ij,ij->i", a, a)[:, np.newaxis]
    d += norms.reshape(1, -1)
    np.maximum(d, 0, out=d)
    return d


def _nearest(xc: np.ndarray, centres: np.ndarray, norms: np.ndarray) -> np.ndarray | None:
    """Label of each row (first of equal distances), or None on a near tie."""
    cc = np.einsum("ij,ij->i", centres, centres)
    d = cc[None, :] - 2.0 * (xc @ centres.T)
    labels = np.argmin(d, axis=1)
    if centres.shape[0] > 1:
        two = np.partition(d, 1, axis=1)[:, :2]
        if (two[:, 1] - two[:, 0] <= _MARGIN * (norms + cc.max())).any():
            return None
    return labels


# -- EM -----------------------------------------------------------------------------
def _em(
    data: Subset, labels: np.ndarray, c: int, reg_covar: float, max_iter: int
) -> tuple[FitResult, float] | None:
    n = data.n
    resp = np.zeros((n, c))
    resp[np.arange(n), labels] = 1.0
    weights, means, variances = _m_step(data, resp, reg_covar)
    if (variances <= 0.0).any():  # scikit-learn raises its own error: let it
        return None
    weights = weights / n
    lb = -np.inf
    converged = False
    for _ in range(max_iter):
        prev = lb
        log_resp, lb = _e_step(data, weights, means, variances)
        weights, means, variances = _m_step(data, np.exp(log_resp), reg_covar)
        if (variances <= 0.0).any():
            return None
        weights = weights / weights.sum()
        change = abs(lb - prev)
        if _close(change, _EM_TOL, 1.0 + abs(lb)):
            return None
        if change < _EM_TOL:
            converged = True
            break
    return FitResult(weights, means, variances, converged), lb


def _m_step(
    data: Subset, resp: np.ndarray, reg_covar: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nk = resp.sum(axis=0) + _EPS10
    rt = resp.T
    means = (rt @ data.x) / nk[:, None]
    avg_x2 = (rt @ data.xx) / nk[:, None]
    return nk, means, (avg_x2 - means**2 + reg_covar).mean(axis=1)


def _e_step(
    data: Subset, weights: np.ndarray, means: np.ndarray, variances: np.ndarray
) -> tuple[np.ndarray, float]:
    """Log responsibilities and the mean log-likelihood (scikit-learn's lower bound),
    in scikit-learn's operations and order."""
    prec_chol = 1.0 / np.sqrt(variances)
    k = data.k
    log_det = k * np.log(prec_chol)
    prec = prec_chol**2
    log_prob = (
        np.sum(means**2, axis=1) * prec - 2 * (data.x @ means.T * prec) + np.outer(data.norms, prec)
    )
    weighted = -0.5 * (k * _LOG_2PI + log_prob) + log_det + np.log(weights)
    norm = _logsumexp_rows(weighted)
    return weighted - norm[:, np.newaxis], float(np.mean(norm))


def _logsumexp_rows(a: np.ndarray) -> np.ndarray:
    """scikit-learn's ``_logsumexp(a, axis=1)`` (1.7+: the maxima are counted, the other
    terms added with ``log1p``), the same sums of the same terms (a maximum's own term,
    ``exp(-inf)`` there, is the 0 put in its place here; ``a`` is finite)."""
    top = np.max(a, axis=1, keepdims=True)
    at_top = a == top
    e = np.exp(a - top)
    e[at_top] = 0.0
    m = np.sum(at_top, axis=1, keepdims=True, dtype=np.float64)
    s = np.sum(e, axis=1, keepdims=True, dtype=np.float64)
    s = np.where(s == 0, s, s / m)
    return np.squeeze(np.log1p(s) + np.log(m) + top, axis=1)
