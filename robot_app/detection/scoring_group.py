"""Several fitted detectors scoring the same input: the features once, one pass of mixtures.

A sensor with several floor models (``robot_app.floor_union``) scores every frame under
each of them. Built the same way (same detection range, same pre-processing settings),
they make the same features of a frame, so the features (ambient removal, normalisation,
trimming: most of a frame's cost) are computed once, and every component of every
mixture of every detector (each one's full model and fold models) is scored in one
``MixtureStack`` pass; each detector then ranks its own rows among its own references
(``MixtureDetector._score_rows``), exactly what its ``score`` does with them.

Detectors whose features differ (another window, another sigma, another class) are
grouped apart, each group with its own features and pass; a detector that says nothing
of its features (``_feature_key() is None``) or is no ``MixtureDetector`` scores alone.
"""

from __future__ import annotations

import numpy as np

from .detector import MixtureDetector
from .mixture import MixtureStack


class ScoringGroup:
    """``models``: fitted detectors (any with ``score``); ``score(x)`` gives each one's
    ``score(x)`` dict, in order, from shared work where their features agree."""

    def __init__(self, models: list) -> None:
        self.models = list(models)
        self._built: tuple | None = None  # (each model's scorer, feature key, the passes)

    def score(self, x: np.ndarray) -> list[dict[str, np.ndarray]]:
        """Each model's ``score(x)``: the same keys and shapes, equal to rounding."""
        out: list = [None] * len(self.models)
        scorers, passes = self._passes()
        for members, stack in passes:
            if stack is None:
                out[members[0]] = self.models[members[0]].score(x)
                continue
            first = self.models[members[0]]
            first._check_fitted()
            zone_all, joint_all = stack.scores(first._features(x, fitting=False))
            start = 0
            for i in members:
                m = self.models[i]
                rows = slice(start, start + 1 + len(m.fold_mixtures_))
                out[i] = m._score_rows(zone_all[rows], joint_all[rows], scorers[i])
                start = rows.stop
        return out

    def _passes(self) -> tuple[tuple, list[tuple[list[int], MixtureStack | None]]]:
        """Each model's scorer, and ``(model indices, stack)`` per group of equal features
        (stack None: alone), built once and again whenever a model's scoring constants
        were rebuilt (a refit or replaced learned arrays) or its features' settings
        changed (``set_params``)."""
        scorers = tuple(
            m._scorer() if isinstance(m, MixtureDetector) and hasattr(m, "mixture_") else None
            for m in self.models
        )
        keys = tuple(
            m._feature_key() if sc is not None else None
            for m, sc in zip(self.models, scorers, strict=True)
        )
        built = self._built
        if (
            built is None
            or any(a is not b for a, b in zip(built[0], scorers, strict=True))
            or built[1] != keys
        ):
            built = self._built = (scorers, keys, self._group(keys))
        return built[0], built[2]

    def _group(self, feature_keys: tuple) -> list[tuple[list[int], MixtureStack | None]]:
        keys: list = []
        members: list[list[int]] = []
        for i, key in enumerate(feature_keys):
            if key is not None and key in keys:
                members[keys.index(key)].append(i)
            else:
                keys.append(key)
                members.append([i])
        passes = []
        for key, idx in zip(keys, members, strict=True):
            if key is None:
                passes.append((idx, None))
                continue
            ms = [self.models[i] for i in idx]
            mixtures = [mix for m in ms for mix in (m.mixture_, *m.fold_mixtures_)]
            passes.append((idx, MixtureStack(mixtures, ms[0]._groups())))
        return passes
