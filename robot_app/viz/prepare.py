"""What the robot's process works out for the view, cheaply, before a message goes to the
view process: sensors and model summaries as plain dicts, and what of a model the
histogram view needs (its windows, pre-processing settings and component means). No
rerun here.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

DEFAULT_RANGE_M = 1.0


def sensor_dicts(info: Mapping[str, Any]) -> list[dict[str, Any]]:
    """``info["sensors"]`` (or the world's mounts) as dicts with every key filled."""
    world = info.get("world")
    items = info.get("sensors")
    if not items and world is not None:
        items = [
            {
                "name": m.name,
                "position": m.position,
                "yaw_deg": m.yaw_deg,
                "pitch_deg": m.pitch_deg,
                "roll_deg": m.roll_deg,
            }
            for m in world.sensors
        ]
    out = []
    for s in items or []:
        out.append(
            {
                "name": str(s["name"]),
                "position": [
                    float(v) for v in s.get("position", s.get("position_m", (0.0, 0.0, 0.1)))
                ],
                "yaw_deg": float(s.get("yaw_deg", 0.0)),
                "pitch_deg": float(s.get("pitch_deg", 0.0)),
                "roll_deg": float(s.get("roll_deg", 0.0)),
                "range_m": float(s.get("range_m") or DEFAULT_RANGE_M),
            }
        )
    return out


def model_summary(model: Any, summary: Mapping[str, Any] | None) -> dict[str, Any]:
    """Component count, estimated false-positive rate, target FPR and range of a model,
    from ``summary`` first (keys ``n_components``/``components``, ``estimated_fpr``/
    ``expected_fpr``/``fpr``/``false_positive_rate``, ``target_fpr``, ``range_m`` (a
    number, or per zone: the largest is shown)), else the model. Plain numbers only."""
    s = dict(summary or {})

    def pick(*keys, default=None):
        for k in keys:
            if s.get(k) is not None:
                return s[k]
        return default

    return {
        "n_components": _num(
            pick("n_components", "components", default=getattr(model, "n_components_", None))
        ),
        "estimated_fpr": _num(pick("estimated_fpr", "expected_fpr", "fpr", "false_positive_rate")),
        "target_fpr": _num(pick("target_fpr", default=getattr(model, "target_fpr", None))),
        "range_m": _scalar_range(pick("range_m")),
        "n_frames": _num(pick("n_frames", default=getattr(model, "n_frames_", None))),
    }


def _num(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if v is None or isinstance(v, (int, float, str)):
        return v
    return str(v)


def _scalar_range(v: Any) -> float | None:
    """A range, or the largest of per-zone ranges."""
    if v is None:
        return None
    arr = np.asarray(v, float).ravel()
    return float(arr.max()) if arr.size else None


def _trim(model: Any) -> Any:
    trim = getattr(model, "trim_", None)
    return getattr(model, "trim", None) if trim is None else trim


def zone_windows(model: Any) -> list[tuple[int, int]] | None:
    """Each zone's kept bins ``[(start, stop)] * zones`` of a histogram model (one window
    for all zones, or one per zone), None for a model without a trim."""
    trim = _trim(model)
    if trim is None:
        return None
    n_zones = int(getattr(model, "n_zones_", 9))
    if np.ndim(trim[0]) > 0:
        return [(int(a), int(b)) for a, b in trim]
    return [(int(trim[0]), int(trim[1]))] * n_zones


def model_view(model: Any) -> tuple[dict[str, Any], np.ndarray] | None:
    """What the histogram view needs of a model, once per model: ``(fields, means)``.

    ``fields``: ``windows`` (each zone's kept bins), ``per_zone`` and the pre-processing
    settings (``sigma``, ``ambient``, ``normalize``, ``norm``, ``norm_range``) with which
    the view process recomputes the features exactly as ``SurfaceModel`` does;
    ``means``: the mixture's component means ``(components, features)``. None for a
    model whose features are not the paper's pre-processing (the distance and peak
    baselines, or any other feature map): the view then shows no model histograms.
    """
    from robot_app.detection import SurfaceModel

    mixture = getattr(model, "mixture_", None)
    if mixture is None or getattr(type(model), "_features", None) is not SurfaceModel._features:
        return None
    windows = zone_windows(model)
    if windows is None:
        return None
    means = np.asarray(getattr(mixture, "means", getattr(mixture, "means_", None)), float)
    if means.ndim != 2 or means.shape[1] != sum(b - a for a, b in windows):
        return None
    fields = {
        "windows": [list(w) for w in windows],
        "per_zone": bool(np.ndim(_trim(model)[0]) > 0),
        "sigma": float(model.sigma),
        "ambient": bool(model.ambient),
        "normalize": bool(model.normalize),
        "norm": str(model.norm),
        "norm_range": str(model.norm_range),
    }
    return fields, means


def path_check(info: Mapping[str, Any]) -> dict[str, Any] | None:
    """The policy's path-check zones and map lifetimes from a session's ``info``
    (``info["config"]["policy"]``, ``info["cruise_mps"]``, else the config's cruise
    speed): ``{"zones": {name: [[x, y], ...]}, "ttl_s": {kind: seconds}}`` in the robot
    frame (``geometry.path_zones``); None when the info has no policy config."""
    from robot_app.viz.geometry import path_zones

    pol = (info.get("config") or {}).get("policy")
    if not isinstance(pol, Mapping):
        return None
    cruise = info.get("cruise_mps")
    cruise = float(pol.get("cruise_mps", 0.0) if cruise is None else cruise)
    zones = path_zones(pol, cruise)
    ttl = {"object": float(pol["map_object_s"]), "unknown": float(pol["map_object_s"]),
           "missing": float(pol["map_missing_s"])}  # fmt: skip
    return {"zones": {k: v.tolist() for k, v in zones.items()}, "ttl_s": ttl}


def map_arrays(x, y, kinds, age_s, ttl_s: Mapping[str, float]) -> dict[str, np.ndarray]:
    """``LocalMap.in_robot_frame``'s ``(x, y, kinds, age_s)`` as the view's arrays:
    ``xy (n, 2)``, ``kind (n,) uint8`` (index into ``geometry.MAP_KINDS``; another kind
    counts as ``unknown``), ``age_s`` and each point's lifetime ``ttl_s``."""
    from robot_app.viz.geometry import MAP_KINDS

    code = {k: i for i, k in enumerate(MAP_KINDS)}
    k = np.array([code.get(str(s), code["unknown"]) for s in kinds], np.uint8)
    life = np.array([float(ttl_s.get(MAP_KINDS[i], 0.0)) for i in k], float)
    xy = np.stack([np.asarray(x, float), np.asarray(y, float)], axis=1).reshape(-1, 2)
    return {"xy": xy, "kind": k, "age_s": np.asarray(age_s, float).ravel(), "ttl_s": life}
