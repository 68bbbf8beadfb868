"""What every planar-surface detector shares: model selection, conformal calibration, scoring.

A detector turns its input into a feature matrix ``(n, k)`` whose columns split into
contiguous groups, one per zone (``_features``, ``_groups``); everything else is common.

Model selection (``selection``): a spherical mixture is fitted for component counts from
``components`` (capped so that every calibration fold can fit them) and one is kept:

- ``"cv"`` (default): most held-out log-likelihood over contiguous folds of the frames
  it is given (``n_folds`` for the model on all frames, 3 inside each calibration fold's
  training frames, which bounds the cost); the count sweep stops once three counts in a
  row are no better than the best. A component that holds one frame earns nothing on
  held-out frames, so this does not run to the edge.
- ``"bic"``: least ``rho ln(n) - 2 sum log L`` (same stop). A component holding one
  frame collapses to the variance floor and gains about ``k/2 ln(spread / reg_covar)``;
  BIC charges ``k/2 ln(n)``, so once the frames' spread exceeds ``n * reg_covar`` (30
  simulated carpet frames normalised over a 0.6 m trim) BIC runs to the edge too.
- ``"aic"``: the paper's Eq. 4, least ``2 rho - 2 sum log L`` over every count (as the
  paper's tables were made). On floors it takes the largest count allowed, for the
  same reason with a smaller charge.

Whichever is used, ``fit`` warns when the choice is the largest count tried.

Calibration (``conformal``): the reference scores and the query scores come from the same
models. ``"cross"`` (default, cross-conformal / CV+): the frames are cut into ``n_folds``
contiguous folds (calibration frames come from one drive, neighbours look alike, and a
shuffled split would make new ground look more familiar than it is); for each fold a
model is selected *and* fitted on the other folds only, scores its own fold, and scores
every query. A query's p-value is

    p = (1 + sum_k #{i in fold k : s_k(x_i) <= s_k(x)}) / (n + 1)

with ``s_k`` the log-likelihood under fold model ``k``. ``"split"``: one model selected
and fitted on the first half of the frames, the second half its reference (the same
formula with one fold).

Guarantee (for exchangeable frames, marginal over the calibration set and the query; a
frame from a drive over the same floor is close to that, not exactly): with
``conformal="split"``, ``P(p <= a) <= a`` for every ``a`` (split conformal; Vovk et al.
2005, Bates et al. 2023). With ``"cross"``, ``P(p <= a) <= 2a + (1 - K/n) / (K + 1)``
in the worst case (the CV+ bound of Barber, Candes, Ramdas & Tibshirani 2021,
Theorem 4); measured over 40 calibration draws of simulated carpet it is at or below
``a`` (0.070, 0.086, 0.077 at ``a = 0.1`` for 30, 60, 120 frames; 0.024, 0.037, 0.039
at 0.05: tests/benchmarks/bench_calibration.py). ``is_deviation = p <= target_fpr``. The
smallest possible p-value is ``1 / (n_ref + 1)``: with fewer reference frames than
``1/target_fpr - 1`` (19 at 0.05) ``is_deviation`` can never fire, and ``fit`` warns.

Zones: each zone's marginal log-likelihood (exact for a spherical mixture) gets a p-value
the same way (``zone_p_value``), for steering. Reacting to *any* zone's p-value tests
nine times and sees up to nine times ``target_fpr`` (measured: 0.21 at 0.05). The
frame-level p-value (``p_value``, the one ``is_deviation`` uses) is the conformal p-value
of one statistic per frame over all zones, so its guarantee holds for the frame whatever
zone deviates. ``frame_statistic="min_zone"`` (default): the least standardised zone
log-likelihood, ``min_z (ll_z - mean_z) / sd_z`` with each fold model's mean and sd over
its own training frames: a deviation in one zone counts fully (mean AUROC over the
paper's eight simulated objects on carpet 0.90-0.94 against 0.88-0.91 for the joint,
three seeds; ``tests/benchmarks/bench_calibration.py``).
``"joint"``: the joint log-likelihood over all zones (the paper's score).

Cost: a calibration fits each (frames, count) pair once (``_Fits``: the full model's
cross-validation fits on exactly the frames each calibration fold's model is then fitted
on), every fit by ``fit_spherical``'s numpy EM; scoring stacks the full model and the
fold models into one ``MixtureStack``, so a query costs one pass whatever the folds.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable

import numpy as np

from drivers.errors import ModelError

from . import em
from .mixture import (
    MixtureStack,
    SphericalMixture,
    _threadpools,
    aic,
    bic,
    fit_spherical_sklearn,
)
from .persistence import fingerprint, load_detector, save_detector
from .tail import ExponentialTail, fit_tail, log_p_values

log = logging.getLogger(__name__)

SELECTIONS = ("cv", "bic", "aic")
CONFORMALS = ("cross", "split")
FRAME_STATISTICS = ("min_zone", "joint")
_PATIENCE = 3  # bic / cv: stop the sweep after this many counts no better than the best
_INNER_FOLDS = 3  # cv inside each calibration fold's training frames (cost: K x 3 fits)
_CACHES = ("_scorer_cache", "_tail_cache")  # derived from the learned attributes, rebuilt on use
_SMALL_BATCH = 1 << 20  # comparisons counted at once below this many (else searchsorted)


def _cv_train(n: int, folds: int) -> int:
    """The smallest training set of ``folds`` contiguous folds of ``n`` frames."""
    return n - math.ceil(n / max(1, min(folds, n)))


class MixtureDetector:
    """Base class: subclasses define ``_features``, ``_param_names`` and input checks."""

    _param_names: tuple[str, ...] = (
        "components",
        "target_fpr",
        "random_state",
        "selection",
        "conformal",
        "frame_statistic",
        "n_folds",
        "reg_covar",
        "n_init",
        "max_iter",
    )

    def __init__(
        self,
        *,
        components: Iterable[int] = range(1, 16),
        target_fpr: float = 0.05,
        random_state: int | None = 0,
        selection: str = "cv",
        conformal: str = "cross",
        frame_statistic: str = "min_zone",
        n_folds: int = 5,
        reg_covar: float = 1e-6,
        n_init: int = 1,
        max_iter: int = 100,
    ) -> None:
        self.components = components
        self.target_fpr = target_fpr
        self.random_state = random_state
        self.selection = selection
        self.conformal = conformal
        self.frame_statistic = frame_statistic
        self.n_folds = n_folds
        self.reg_covar = reg_covar
        self.n_init = n_init
        self.max_iter = max_iter

    # -- scikit-learn estimator protocol ----------------------------------------------
    def get_params(self, deep: bool = True) -> dict:
        """The constructor parameters, as stored (``sklearn.base.clone`` relies on it)."""
        return {name: getattr(self, name) for name in self._param_names}

    def set_params(self, **params) -> MixtureDetector:
        """Set constructor parameters by name; returns ``self``."""
        for name, value in params.items():
            if name not in self._param_names:
                raise ModelError(
                    f"{type(self).__name__} has no parameter {name!r}; "
                    f"known: {list(self._param_names)}"
                )
            setattr(self, name, value)
        return self

    # -- subclass hooks -------------------------------------------------------------
    def _features(self, x: np.ndarray, *, fitting: bool) -> np.ndarray:
        """Input -> feature matrix ``(n, k)``; validates the input."""
        raise NotImplementedError

    def _check_loaded(self) -> None:
        """Validate what ``load`` restored (subclasses check their learned windows)."""

    def _groups(self) -> int | tuple[int, ...]:
        """How the features split into zones: a count of equal groups, or their sizes."""
        return self.n_zones_

    def _feature_key(self) -> tuple | None:
        """What ``_features(x, fitting=False)`` depends on besides ``x``, as a value:
        detectors with equal keys make the same features of the same input, so a group of
        them can compute the features once (``scoring_group``). None: never shared."""
        return None

    def _histogram_shape(self, h: np.ndarray, *, fitting: bool) -> None:
        """Check ``h (n, zones, bins)``; remember the shape when fitting, else compare."""
        if h.ndim != 3:
            hint = " (one frame? pass H[None])" if h.ndim == 2 else ""
            raise ModelError(f"expected histograms of shape (n, zones, bins), got {h.shape}{hint}")
        if 0 in h.shape:
            raise ModelError(f"no histograms: got shape {h.shape}")
        if fitting:
            self.n_zones_, self.n_bins_ = int(h.shape[1]), int(h.shape[2])
        elif h.shape[1:] != (self.n_zones_, self.n_bins_):
            raise ModelError(
                f"model was fitted on (n, {self.n_zones_}, {self.n_bins_}) histograms, "
                f"got {h.shape}"
            )

    # -- fitting -------------------------------------------------------------------
    def fit(self, x: np.ndarray) -> MixtureDetector:
        """Fit the surface model to frames of a deviation-free plane; returns ``self``.

        ``x``: the detector's input for ``n`` planar frames (``(n, zones, bins)`` raw
        counts for histogram models); ``n >= 4`` with the defaults, 30+ for useful
        p-values. Learned attributes of an earlier fit are cleared first.
        """
        self._check_params()
        for name in [k for k in vars(self) if k.endswith("_") or k in _CACHES]:
            delattr(self, name)  # a refit that fails must not leave the old model half-there
        feats = self._features(x, fitting=True)
        n = feats.shape[0]
        n_folds = min(int(self.n_folds), n)
        folds = _calibration_folds(n, n_folds, self.conformal)
        largest = n - max(len(f) for f in folds)  # the smallest training set
        if self.selection == "cv":  # the full model's folds, and those inside each fold
            largest = min(_cv_train(n, n_folds), _cv_train(largest, _INNER_FOLDS))
        if largest < 2:  # every fold model (and inner fold) is fitted on 2 or more frames
            raise ModelError(
                f"fit needs more frames: {n} frames leave {max(largest, 0)} to fit a fold "
                f"model ({self.conformal} conformal, {n_folds} folds, selection "
                f"{self.selection!r}); at least 2 are needed (4 frames with the defaults), "
                "and 30+ for useful p-values"
            )
        tried = sorted({int(c) for c in self.components if 1 <= int(c) <= largest})
        if not tried:
            raise ModelError(
                f"no component count in {list(self.components)} fits {n} frames "
                f"with {n_folds} folds (at most {max(largest, 0)})"
            )
        fits = _Fits(self, feats)
        with _threadpools().limit(limits=1):  # small products: one thread is faster
            c, mixture, crit, aics = self._select(fits, np.arange(n), tried)
            self._calibrate(fits, folds, tried, mixture)
        self.mixture_ = mixture
        self.n_components_ = c
        self.components_tried_ = np.array(tried)
        self.criterion_ = crit
        self.aic_ = aics
        self.n_frames_ = n
        if len(tried) > 1 and c == tried[-1]:
            log.warning(
                "%s chose %d components, the largest tried (%s): the criterion may not have "
                "a minimum in range; consider selection='cv' or more components",
                self.selection,
                c,
                tried,
            )
        n_ref = self.calibration_log_likelihood_.shape[0]
        if 1.0 / (n_ref + 1) > self.target_fpr:
            log.warning(
                "%d reference frames: the smallest p-value is 1/%d = %.3f > target_fpr %.3f, "
                "so is_deviation can never fire; collect at least %d frames",
                n_ref,
                n_ref + 1,
                1.0 / (n_ref + 1),
                self.target_fpr,
                (math.ceil(1.0 / self.target_fpr) - 1) * (n // n_ref),
            )
        return self

    def _select(
        self, fits: _Fits, idx: np.ndarray, tried: list[int], cv_folds: int | None = None
    ) -> tuple[int, SphericalMixture, np.ndarray, np.ndarray]:
        """Choose a count on frames ``idx`` by ``selection``: ``(c, mixture, criterion, aic)``.

        ``criterion`` and ``aic`` hold one value per count tried (NaN where the sweep
        stopped early); lower criterion is better. ``cv_folds``: folds of held-out
        likelihood (default ``n_folds``). Every fit comes from ``fits``, so a mixture
        that another part of the calibration already fitted on the same frames is reused.
        """
        crit = np.full(len(tried), np.nan)
        aics = np.full(len(tried), np.nan)
        best = 0
        feats = fits.feats[idx]
        for j, c in enumerate(tried):
            if self.selection == "cv":
                k = int(self.n_folds) if cv_folds is None else cv_folds
                crit[j] = -2.0 * self._held_out_log_likelihood(fits, idx, c, k)
            else:
                m = fits.get(idx, c)
                aics[j] = aic(m, feats)
                crit[j] = aics[j] if self.selection == "aic" else bic(m, feats)
            if crit[j] < crit[best]:  # ties: the first, i.e. the fewest components
                best = j
            if self.selection != "aic" and j - best >= _PATIENCE:
                break
        c = tried[best]
        mixture = fits.get(idx, c)
        if self.selection == "cv":
            aics[best] = aic(mixture, feats)
        return c, mixture, crit, aics

    def _held_out_log_likelihood(self, fits: _Fits, idx: np.ndarray, c: int, folds: int) -> float:
        n = idx.shape[0]
        total = 0.0
        for held in np.array_split(np.arange(n), min(folds, n)):
            m = fits.get(idx[_without(n, held)], c)
            total += float(m.log_density(fits.feats[idx[held]]).sum())
        return total

    def _calibrate(
        self, fits: _Fits, folds: list[np.ndarray], tried: list[int], full: SphericalMixture
    ) -> None:
        """Fold models (each selected and fitted without its fold) and their references.

        Every calibration frame is scored under every fold model in one pass, by the
        same stack of mixtures (``full`` first) that scores queries; each fold model's
        zone centre and scale come from its training frames' rows, its references from
        its own fold's.
        """
        feats = fits.feats
        n = feats.shape[0]
        models, comps, trains = [], [], []
        fold_of = np.full(n, -1, dtype=np.int64)
        for k, held in enumerate(folds):
            train = _without(n, held)
            cap = len(train)
            if self.selection == "cv":
                cap = _cv_train(cap, _INNER_FOLDS)
            c, m, _, _ = self._select(
                fits, train, [t for t in tried if t <= cap], cv_folds=_INNER_FOLDS
            )
            models.append(m)
            comps.append(c)
            trains.append(train)
            fold_of[held] = k
        zone_all, joint_all = MixtureStack([full, *models], self._groups()).scores(feats)
        zone_all, joint_all = zone_all[1:], joint_all[1:]  # (folds, n, zones), (folds, n)
        joint, zone, stat, centers, scales = [], [], [], [], []
        for k, held in enumerate(folds):
            # The zones' scale, from the fold model's own training frames only (so the
            # statistic stays a function of the model: the conformal argument holds).
            zt = zone_all[k, trains[k]]
            center, scale = zt.mean(axis=0), zt.std(axis=0)
            scale = np.where(np.isfinite(scale) & (scale > 0), scale, 1.0)
            centers.append(center)
            scales.append(scale)
            z, j = zone_all[k, held], joint_all[k, held]
            zone.append(z)
            joint.append(j)
            stat.append(self._frame_stat(z, j, center, scale))
        order = np.concatenate(folds)
        self.fold_mixtures_ = models
        self.fold_components_ = np.array(comps, dtype=np.int64)
        self.fold_zone_center_ = np.array(centers)
        self.fold_zone_scale_ = np.array(scales)
        self.calibration_fold_ = fold_of[order]
        self.calibration_log_likelihood_ = np.concatenate(joint)
        self.calibration_zone_log_likelihood_ = np.concatenate(zone, axis=0)
        self.calibration_statistic_ = np.concatenate(stat)

    def _frame_stat(
        self, zone: np.ndarray, joint: np.ndarray, center: np.ndarray, scale: np.ndarray
    ) -> np.ndarray:
        """The frame statistic (larger = more planar): see ``frame_statistic``. ``zone
        (..., zones)`` with ``center`` and ``scale`` broadcasting against it."""
        if self.frame_statistic == "joint":
            return joint
        return ((zone - center) / scale).min(axis=-1)

    def _check_params(self) -> None:
        try:
            fpr, folds, reg = float(self.target_fpr), int(self.n_folds), float(self.reg_covar)
            n_init, max_iter = int(self.n_init), int(self.max_iter)
            counts = [int(c) for c in self.components]
        except (TypeError, ValueError) as err:
            raise ModelError(
                f"{type(self).__name__}: a parameter has the wrong type ({err})"
            ) from err
        if not 0.0 < fpr < 1.0:
            raise ModelError(f"target_fpr must be in (0, 1), got {self.target_fpr!r}")
        if folds < 2:
            raise ModelError(f"n_folds must be at least 2, got {self.n_folds!r}")
        if not reg >= 0.0:
            raise ModelError(f"reg_covar must be >= 0, got {self.reg_covar!r}")
        if n_init < 1 or max_iter < 1:
            raise ModelError(f"n_init and max_iter must be >= 1, got {n_init}, {max_iter}")
        if not counts:
            raise ModelError("components must list at least one component count")
        if self.selection not in SELECTIONS:
            raise ModelError(f"selection must be one of {SELECTIONS}, got {self.selection!r}")
        if self.conformal not in CONFORMALS:
            raise ModelError(f"conformal must be one of {CONFORMALS}, got {self.conformal!r}")
        if self.frame_statistic not in FRAME_STATISTICS:
            raise ModelError(
                f"frame_statistic must be one of {FRAME_STATISTICS}, got {self.frame_statistic!r}"
            )
        rs = self.random_state
        if rs is not None and (isinstance(rs, bool) or not isinstance(rs, int | np.integer)):
            raise ModelError(f"random_state must be an integer or None, got {rs!r}")

    # -- scoring -------------------------------------------------------------------
    def _check_fitted(self) -> None:
        if not hasattr(self, "mixture_"):
            name = type(self).__name__
            raise ModelError(f"this {name} is not fitted yet: call fit(...) or {name}.load(path)")

    def _scores(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(zone (n, zones), joint (n,))`` under ``mixture_`` (the same pass as ``score``)."""
        self._check_fitted()
        zone, joint = self._scorer().stack.scores(self._features(x, fitting=False))
        return zone[0], joint[0]

    def log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """Log-likelihood of each frame under the surface model (all frames), ``(n,)``."""
        return self._scores(x)[1]

    def zone_log_likelihood(self, x: np.ndarray) -> np.ndarray:
        """Log-likelihood of each zone's part of each frame (exact marginal), ``(n, zones)``."""
        return self._scores(x)[0]

    def planar_p_value(self, x: np.ndarray) -> np.ndarray:
        """The frame-level conformal p-value of each frame, ``(n,)`` (see the module doc)."""
        return self.score(x)["p_value"]

    def deviation_probability(self, x: np.ndarray) -> np.ndarray:
        """``1 - p_value`` of each frame, in [0, 1], ``(n,)``."""
        return self.score(x)["deviation_probability"]

    def is_deviation(self, x: np.ndarray) -> np.ndarray:
        """``p_value <= target_fpr`` per frame, ``(n,)`` bool (guarantee: module doc)."""
        return self.score(x)["is_deviation"]

    def zone_deviation_probability(self, x: np.ndarray) -> np.ndarray:
        """Per-zone ``1 - zone_p_value``, ``(n, zones)``."""
        return self.score(x)["zone_deviation_probability"]

    def score(self, x: np.ndarray) -> dict[str, np.ndarray]:
        """Everything the runner needs for a batch, in one pass over the features.

        Returns a dict of arrays:

        - ``log_likelihood (n,)``, ``zone_log_likelihood (n, zones)``: under the model
          fitted on all calibration frames (``mixture_``);
        - ``p_value (n,)``: the frame-level conformal p-value (the frame statistic under
          every fold model, ranked among that fold's reference frames);
          ``deviation_probability = 1 - p_value``; ``is_deviation = p_value <=
          target_fpr``, whose false-positive rate on planar frames the module docstring
          bounds;
        - ``log_p_value (n,)``: the natural log of the frame-level p-value with its lower
          tail modelled (``tail.py``): equal to ``log(p_value)`` in the body, smaller
          than ``log(1/(n_ref+1))`` for frames beyond every reference (what the
          sequential decision of the robot, ``robot_app.evidence``, accumulates);
        - ``zone_p_value (n, zones)``, ``zone_deviation_probability = 1 - zone_p_value``:
          the same per zone, each valid for its zone alone (for steering).
        """
        self._check_fitted()
        zone_all, joint_all = self._scorer().stack.scores(self._features(x, fitting=False))
        return self._score_rows(zone_all, joint_all)

    def _score_rows(
        self, zone_all: np.ndarray, joint_all: np.ndarray, sc: _Scorer | None = None
    ) -> dict[str, np.ndarray]:
        """``score``'s dict from every model's scores of the batch: ``zone_all (1 + folds,
        n, zones)`` and ``joint_all (1 + folds, n)``, ``mixture_`` first, then the fold
        models (what ``_scorer().stack.scores`` returns, or this model's rows of a larger
        stack: ``robot_app.detection.scoring_group``). ``sc``: ``_scorer()``, if the
        caller has it."""
        sc = self._scorer() if sc is None else sc
        zone, joint = zone_all[0], joint_all[0]  # mixture_
        zk, jk = zone_all[1:], joint_all[1:]  # the fold models, (folds, n, zones)
        t = self._frame_stat(zk, jk, sc.center, sc.scale)  # (folds, n)
        count, zone_count = sc.counts(t, zk)
        n_ref = self.calibration_log_likelihood_.shape[0]
        p = (1.0 + count) / (n_ref + 1.0)
        zone_p = (1.0 + zone_count) / (n_ref + 1.0)
        return {
            "log_likelihood": joint,
            "zone_log_likelihood": zone,
            "p_value": p,
            "log_p_value": log_p_values(p, t.T, sc.weights, self._tail()),
            "zone_p_value": zone_p,
            "deviation_probability": 1.0 - p,
            "is_deviation": p <= self.target_fpr,
            "zone_deviation_probability": 1.0 - zone_p,
        }

    def _tail(self) -> ExponentialTail | None:
        """The lower tail of the reference frame statistics (``tail.py``), cached."""
        cached = self.__dict__.get("_tail_cache")
        if cached is None or cached[0] is not self.calibration_statistic_:
            cached = (self.calibration_statistic_, fit_tail(self.calibration_statistic_))
            self._tail_cache = cached
        return cached[1]

    def _scorer(self) -> _Scorer:
        """The scoring constants of the fitted (or loaded) model, built once (again if
        any learned array it is built from is replaced)."""
        key = (
            self.mixture_,
            *self.fold_mixtures_,
            self.calibration_statistic_,
            self.calibration_zone_log_likelihood_,
            self.calibration_fold_,
            self.fold_zone_center_,
            self.fold_zone_scale_,
        )
        cached = self.__dict__.get("_scorer_cache")
        if (
            cached is None
            or len(cached[0]) != len(key)
            or any(a is not b for a, b in zip(cached[0], key, strict=True))
        ):
            cached = (key, _Scorer(self))
            self._scorer_cache = cached
        return cached[1]

    # -- description -----------------------------------------------------------------
    def summary(self) -> dict:
        """What was fitted, as plain values (for logs and session records).

        Keys: ``class``, ``n_components``, ``components_tried``, ``selection``,
        ``conformal``, ``frame_statistic``, ``fold_components``, ``target_fpr``, ``n_frames``,
        ``n_reference``, ``min_p_value`` (``1/(n_reference+1)``), ``expected_fpr``
        (the largest attainable p-value at or below ``target_fpr``, which is the
        false-positive rate of exchangeable planar frames up to the cross-conformal
        slack) and ``fingerprint``; subclasses add theirs (``trim``, ``range_m``).
        """
        self._check_fitted()
        n_ref = int(self.calibration_log_likelihood_.shape[0])
        return {
            "class": type(self).__name__,
            "n_components": int(self.n_components_),
            "components_tried": [int(c) for c in self.components_tried_],
            "selection": self.selection,
            "conformal": self.conformal,
            "frame_statistic": self.frame_statistic,
            "fold_components": [int(c) for c in self.fold_components_],
            "target_fpr": float(self.target_fpr),
            "n_frames": int(self.n_frames_),
            "n_reference": n_ref,
            "min_p_value": 1.0 / (n_ref + 1),
            "expected_fpr": math.floor(float(self.target_fpr) * (n_ref + 1) + 1e-9) / (n_ref + 1),
            "fingerprint": self.fingerprint(),
        }

    # -- persistence ---------------------------------------------------------------
    def fingerprint(self) -> str:
        """Hex SHA-256 over the class, parameters, learned sizes and arrays.

        The same digest ``save`` writes into the model file (and ``load`` checks), so a
        session log can say exactly which model made a decision.
        """
        self._check_fitted()
        return fingerprint(self)

    def save(self, path) -> None:
        """Write the fitted model to ``path`` (``.npz`` arrays + JSON metadata, no pickle)."""
        self._check_fitted()
        save_detector(self, path)

    @classmethod
    def load(cls, path):
        """Read a model written by ``save``; refuses other classes, versions or damage."""
        return load_detector(path, cls)


def _calibration_folds(n: int, n_folds: int, conformal: str) -> list[np.ndarray]:
    """Contiguous reference blocks: ``n_folds`` of them (cross), or the second half (split)."""
    if conformal == "split":
        return [np.arange(n // 2, n)]
    return np.array_split(np.arange(n), n_folds)


def _without(n: int, held: np.ndarray) -> np.ndarray:
    """``np.setdiff1d(np.arange(n), held)``, the frames outside ``held``, in order."""
    keep = np.ones(n, dtype=bool)
    keep[held] = False
    return np.flatnonzero(keep)


def _count_at_most(ref_sorted: np.ndarray, scores: np.ndarray) -> np.ndarray:
    """Per column, how many of ``ref_sorted (m, z)`` are <= each of ``scores (n, z)``
    (what ``searchsorted(side="right")`` counts): one comparison for small batches (one
    frame on the robot), a search per column for large ones."""
    n, z = scores.shape
    if n * ref_sorted.shape[0] * z <= 1 << 20:
        return (ref_sorted[None, :, :] <= scores[:, None, :]).sum(axis=1)
    return np.stack(
        [np.searchsorted(ref_sorted[:, j], scores[:, j], side="right") for j in range(z)], axis=1
    )


class _Fits:
    """Every mixture one ``fit`` needs, each fitted once: keyed by (frames, count).

    The full model's cross-validation fits count ``c`` on the frames outside each
    calibration fold, exactly the frames that fold's own model is then fitted on; inner
    folds of different calibration folds share training sets too. A fit is a function
    of its frames, its count and the settings, so reusing it changes nothing.
    """

    def __init__(self, det: MixtureDetector, feats: np.ndarray) -> None:
        if not np.isfinite(feats).all():
            raise ModelError(
                f"fit_spherical: the features hold {int((~np.isfinite(feats)).sum())} "
                "non-finite values"
            )
        self.det, self.feats = det, feats
        self._subsets: dict[bytes, em.Subset] = {}
        self._fits: dict[tuple[bytes, int], SphericalMixture] = {}

    def get(self, idx: np.ndarray, c: int) -> SphericalMixture:
        key = np.asarray(idx, dtype=np.int64).tobytes()
        m = self._fits.get((key, c))
        if m is None:
            sub = self._subsets.get(key)
            if sub is None:
                sub = self._subsets[key] = em.Subset(self.feats[idx])
            m = self._fits[(key, c)] = self._fit(sub, c)
        return m

    def _fit(self, sub: em.Subset, c: int) -> SphericalMixture:
        det = self.det
        settings = dict(reg_covar=float(det.reg_covar), n_init=int(det.n_init))
        settings["max_iter"] = int(det.max_iter)
        if det.random_state is not None:  # else a fresh draw each time: scikit-learn
            out = em.fit(sub, c, random_state=int(det.random_state), **settings)
            if out is not None:
                if not out.converged:
                    log.warning(
                        "EM did not converge: %d components, %d iterations", c, det.max_iter
                    )
                return SphericalMixture(out.weights, out.means, out.variances)
        return fit_spherical_sklearn(sub.x, c, random_state=det.random_state, **settings)


class _Scorer:
    """What scoring needs of a fitted model: all its mixtures stacked (``mixture_``
    first, then the fold models), each fold's zone centre and scale, and its reference
    scores sorted, padded with +inf (never at or below a score) to one array."""

    def __init__(self, det: MixtureDetector) -> None:
        self.stack = MixtureStack([det.mixture_, *det.fold_mixtures_], det._groups())
        self.center = np.asarray(det.fold_zone_center_)[:, None, :]  # (folds, 1, zones)
        self.scale = np.asarray(det.fold_zone_scale_)[:, None, :]
        fold = det.calibration_fold_
        n_folds = len(det.fold_mixtures_)
        stat = [np.sort(det.calibration_statistic_[fold == k]) for k in range(n_folds)]
        zone = [
            np.sort(det.calibration_zone_log_likelihood_[fold == k], axis=0) for k in range(n_folds)
        ]
        self.ref, self.zone_ref = stat, zone
        # each fold's share of the references (the tail's weights)
        n_ref = det.calibration_log_likelihood_.shape[0]
        self.weights = np.bincount(fold, minlength=n_folds) / n_ref
        m = max(len(r) for r in stat)
        n_zones = zone[0].shape[1]
        self.ref_pad = np.full((n_folds, m), np.inf)
        self.zone_ref_pad = np.full((n_folds, m, n_zones), np.inf)
        for k in range(n_folds):
            self.ref_pad[k, : len(stat[k])] = stat[k]
            self.zone_ref_pad[k, : len(stat[k])] = zone[k]

    def counts(self, t: np.ndarray, zone: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Over all folds, how many of fold ``k``'s references are at or below the
        frame statistic ``t (folds, n)`` and each zone score ``zone (folds, n, zones)``."""
        n = t.shape[1]
        if n * self.zone_ref_pad.size <= _SMALL_BATCH:
            count = (self.ref_pad[None, :, :] <= t.T[:, :, None]).sum(axis=(1, 2))
            zone_count = (
                self.zone_ref_pad[None, :, :, :] <= zone.transpose(1, 0, 2)[:, :, None, :]
            ).sum(axis=(1, 2))
            return count.astype(np.float64), zone_count.astype(np.float64)
        count = np.zeros(n)
        zone_count = np.zeros(zone.shape[1:])
        for k in range(len(self.ref)):
            count += np.searchsorted(self.ref[k], t[k], side="right")
            zone_count += _count_at_most(self.zone_ref[k], zone[k])
        return count, zone_count
