"""Saving and loading detectors: ``.npz`` arrays plus JSON metadata, never pickle.

One file. It is a zip (numpy's ``.npz``) holding the learned arrays and one more entry,
``metadata``, a UTF-8 JSON document stored as a byte array:

```
{"format": "robot_app.detector", "format_version": 1, "class": "SurfaceModel",
 "package_version": "0.1.0", "params": {...}, "learned": {...}, "sha256": "..."}
```

``sha256`` covers every array's dtype, shape and bytes in a fixed order, so a file that was
truncated, edited or mixed up is refused. Loading uses ``allow_pickle=False`` and parses
JSON only: nothing in a model file can run code. Writes go to a temporary file that
replaces the target only when complete, so a crash never leaves half a model behind.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from drivers.errors import ModelFileError

from .mixture import SphericalMixture

FORMAT = "robot_app.detector"
FORMAT_VERSION = 1
_ARRAYS = (
    "weights",
    "means",
    "variances",
    "calibration_log_likelihood",
    "calibration_zone_log_likelihood",
    "components_tried",
    "aic",
)
_LEARNED = ("n_components_", "n_frames_", "n_zones_", "n_bins_")


def _digest(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_detector(model, path: str | os.PathLike) -> None:
    from robot_app import __version__

    path = Path(path)
    m: SphericalMixture = model.mixture_
    arrays = {
        "weights": m.weights,
        "means": m.means,
        "variances": m.variances,
        "calibration_log_likelihood": model.calibration_log_likelihood_,
        "calibration_zone_log_likelihood": model.calibration_zone_log_likelihood_,
        "components_tried": np.asarray(model.components_tried_, dtype=np.int64),
        "aic": np.asarray(model.aic_, dtype=np.float64),
    }
    learned = {k: int(getattr(model, k)) for k in _LEARNED if hasattr(model, k)}
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "class": type(model).__name__,
        "package_version": __version__,
        "params": model.get_params(),
        "learned": learned,
        "sha256": _digest(arrays),
    }
    payload = np.frombuffer(json.dumps(meta, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, metadata=payload, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def load_detector(path: str | os.PathLike, cls):
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    try:
        with np.load(path, allow_pickle=False) as z:
            contents = {name: z[name] for name in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as err:
        raise ModelFileError(f"{path}: not a readable model file ({err})") from err
    meta = _read_metadata(path, contents)
    if meta["class"] != cls.__name__:
        raise ModelFileError(f"{path}: holds a {meta['class']}, not a {cls.__name__}")
    missing = [n for n in _ARRAYS if n not in contents]
    extra = sorted(set(contents) - set(_ARRAYS) - {"metadata"})
    if missing or extra:
        raise ModelFileError(f"{path}: arrays missing {missing} or unexpected {extra}")
    if _digest(contents) != meta["sha256"]:
        raise ModelFileError(f"{path}: checksum mismatch: the file was altered or damaged")
    params = meta["params"]
    if not isinstance(params, dict) or set(params) != set(cls._param_names):
        raise ModelFileError(f"{path}: parameters {sorted(params)} do not match {cls.__name__}")
    model = cls(**params)
    _restore(path, model, contents, meta["learned"])
    return model


def _read_metadata(path: Path, contents: dict[str, np.ndarray]) -> dict:
    raw = contents.get("metadata")
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise ModelFileError(f"{path}: no metadata entry; not a robot_app model file")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ModelFileError(f"{path}: metadata is not valid JSON ({err})") from err
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise ModelFileError(f"{path}: not a robot_app model file")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{path}: model format version {meta.get('format_version')!r}; this program "
            f"reads version {FORMAT_VERSION} (refit the model)"
        )
    for key in ("class", "params", "learned", "sha256"):
        if key not in meta:
            raise ModelFileError(f"{path}: metadata lacks {key!r}")
    return meta


def _restore(path: Path, model, a: dict[str, np.ndarray], learned: dict) -> None:
    w, mu, var = a["weights"], a["means"], a["variances"]
    c = w.shape[0] if w.ndim == 1 else -1
    ok = (
        c >= 1
        and mu.ndim == 2
        and mu.shape[0] == c
        and var.shape == (c,)
        and all(x.dtype == np.float64 for x in (w, mu, var))
        and np.isfinite(mu).all()
        and np.all(var > 0)
        and np.all(w > 0)
        and abs(float(w.sum()) - 1.0) < 1e-6
    )
    if not ok:
        raise ModelFileError(f"{path}: mixture arrays are inconsistent or invalid")
    if not isinstance(learned, dict) or set(learned) - set(_LEARNED):
        raise ModelFileError(f"{path}: unexpected learned attributes {learned!r}")
    for k, v in learned.items():
        if not isinstance(v, int):
            raise ModelFileError(f"{path}: learned attribute {k} is not an integer")
        setattr(model, k, v)
    zone_ref = a["calibration_zone_log_likelihood"]
    ref = a["calibration_log_likelihood"]
    if (
        learned.get("n_components_") != c
        or "n_zones_" not in learned
        or ref.ndim != 1
        or zone_ref.shape != (ref.shape[0], learned["n_zones_"])
        or mu.shape[1] % learned["n_zones_"]
    ):
        raise ModelFileError(f"{path}: calibration arrays do not match the mixture")
    model.mixture_ = SphericalMixture(weights=w, means=mu, variances=var)
    model.calibration_log_likelihood_ = ref
    model.calibration_zone_log_likelihood_ = zone_ref
    model.components_tried_ = a["components_tried"]
    model.aic_ = a["aic"]
