"""Saving and loading detectors: ``.npz`` arrays plus JSON metadata, never pickle.

One file. It is a zip (numpy's ``.npz``) holding the learned arrays and one more entry,
``metadata``, a UTF-8 JSON document stored as a byte array:

```
{"format": "robot_app.detector", "format_version": 2, "class": "SurfaceModel",
 "package_version": "0.1.0", "params": {...}, "learned": {...}, "sha256": "..."}
```

``sha256`` (the model's ``fingerprint()``) covers the format version, the class, every
constructor parameter, the learned sizes and windows, and every array's dtype, shape and
bytes in a fixed order: a file that was truncated, edited (``target_fpr`` included) or
mixed up is refused. Reading never trusts the file: each zip member is read whole with its
CRC checked and size bounded (the declared sizes before inflating, and the inflated
bytes in bounded chunks while inflating) before numpy parses it, object (pickle) members are refused
before parsing, only JSON is parsed, parameters and arrays are validated, and anything
that goes wrong raises ``ModelFileError`` naming the file. Nothing in a model file can
run code. Writes go to a temporary file that replaces the target only when complete, so
a crash never leaves half a model behind.
"""

from __future__ import annotations

import hashlib
import io
import itertools
import json
import math
import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from drivers.errors import ModelError, ModelFileError

from .mixture import SphericalMixture

FORMAT = "robot_app.detector"
FORMAT_VERSION = 2
MAX_FILE_BYTES = 256 * 2**20  # a model is kilobytes to a few megabytes
# what its members may inflate to, together: checked against the sizes the zip declares
# before anything is inflated, and counted while inflating (a header may lie)
MAX_INFLATED_BYTES = 32 * 2**20
_CHUNK = 1 << 20
_ARRAYS = (
    "weights",
    "means",
    "variances",
    "fold_weights",
    "fold_means",
    "fold_variances",
    "fold_components",
    "fold_zone_center",
    "fold_zone_scale",
    "calibration_statistic",
    "calibration_log_likelihood",
    "calibration_zone_log_likelihood",
    "calibration_fold",
    "components_tried",
    "aic",
    "criterion",
)
_REQUIRED_INTS = ("n_components_", "n_frames_", "n_zones_")
_LEARNED_INTS = (*_REQUIRED_INTS, "n_bins_")
_LEARNED_WINDOWS = ("trim_", "window_")


def _plain(value, what: str):
    """``value`` as JSON types: tuples/ranges/arrays -> lists, numpy scalars -> Python."""
    if isinstance(value, bool | str) or value is None:
        return value
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, int | float):
        return value
    if isinstance(value, range | tuple | list | np.ndarray):
        return [_plain(v, what) for v in value]
    raise ModelError(f"{what} = {value!r} cannot be saved (not a number, string or list)")


def _windows(value):
    """JSON lists back to the tuples ``fit`` stores: ``(a, b)`` or ``((a, b), ...)``."""
    if len(value) == 2 and all(isinstance(v, int) for v in value):
        return (value[0], value[1])
    return tuple((w[0], w[1]) for w in value)


def _canonical(obj) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _header(model) -> dict:
    params = {k: _plain(v, f"parameter {k}") for k, v in model.get_params().items()}
    learned = {k: int(getattr(model, k)) for k in _LEARNED_INTS if hasattr(model, k)}
    for k in _LEARNED_WINDOWS:
        if hasattr(model, k):
            learned[k] = _plain(getattr(model, k), k)
    return {"class": type(model).__name__, "params": params, "learned": learned}


def _arrays(model) -> dict[str, np.ndarray]:
    m: SphericalMixture = model.mixture_
    folds = model.fold_mixtures_
    return {
        "weights": m.weights,
        "means": m.means,
        "variances": m.variances,
        "fold_weights": np.concatenate([f.weights for f in folds]),
        "fold_means": np.concatenate([f.means for f in folds]),
        "fold_variances": np.concatenate([f.variances for f in folds]),
        "fold_components": np.asarray(model.fold_components_, dtype=np.int64),
        "fold_zone_center": np.asarray(model.fold_zone_center_, dtype=np.float64),
        "fold_zone_scale": np.asarray(model.fold_zone_scale_, dtype=np.float64),
        "calibration_statistic": np.asarray(model.calibration_statistic_, dtype=np.float64),
        "calibration_log_likelihood": model.calibration_log_likelihood_,
        "calibration_zone_log_likelihood": model.calibration_zone_log_likelihood_,
        "calibration_fold": np.asarray(model.calibration_fold_, dtype=np.int64),
        "components_tried": np.asarray(model.components_tried_, dtype=np.int64),
        "aic": np.asarray(model.aic_, dtype=np.float64),
        "criterion": np.asarray(model.criterion_, dtype=np.float64),
    }


def _digest(header: dict, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    h.update(f"{FORMAT}|{FORMAT_VERSION}|".encode())
    h.update(_canonical(header))
    for name in _ARRAYS:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"|{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def fingerprint(model) -> str:
    """The SHA-256 a model file of ``model`` carries (parameters, sizes, arrays)."""
    header = json.loads(_canonical(_header(model)))  # exactly what a file would hold
    return _digest(header, _arrays(model))


def save_detector(model, path: str | os.PathLike) -> None:
    from robot_app import __version__

    path = Path(path)
    header = json.loads(_canonical(_header(model)))
    arrays = _arrays(model)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "package_version": __version__,
        **header,
        "sha256": _digest(header, arrays),
    }
    payload = np.frombuffer(_canonical(meta), dtype=np.uint8)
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


def _read_members(path: Path) -> dict[str, np.ndarray]:
    """Every member of the zip at ``path`` as an array; ``ModelFileError`` for anything odd."""
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise ModelFileError(f"{path}: {size} bytes is far too large for a model file")
    with path.open("rb") as f:
        start = f.read(4)
    if start[:2] != b"PK":
        kind = "a single .npy array" if start[:4] == b"\x93NUM" else "not a zip archive"
        raise ModelFileError(f"{path}: not a robot_app model file ({kind})")
    out: dict[str, np.ndarray] = {}
    try:
        with zipfile.ZipFile(path) as z:
            infos = z.infolist()
            declared = sum(i.file_size for i in infos)
            if declared > MAX_INFLATED_BYTES:
                raise ModelFileError(
                    f"{path}: its members declare {declared} bytes inflated, more than a "
                    f"model file holds ({MAX_INFLATED_BYTES}); refused before inflating"
                )
            budget = MAX_INFLATED_BYTES
            for info in infos:
                name = info.filename
                if not name.endswith(".npy") or name[:-4] in out:
                    raise ModelFileError(f"{path}: unexpected member {name!r}")
                if info.flag_bits & 0x1:
                    raise ModelFileError(f"{path}: member {name!r} is encrypted")
                data = _inflate(path, z, info, min(info.file_size, budget))
                budget -= len(data)
                buf = io.BytesIO(data)
                version = np.lib.format.read_magic(buf)
                if version == (1, 0):
                    _, _, dtype = np.lib.format.read_array_header_1_0(buf)
                elif version == (2, 0):
                    _, _, dtype = np.lib.format.read_array_header_2_0(buf)
                else:
                    raise ModelFileError(f"{path}: member {name!r} has npy version {version}")
                if dtype.hasobject:
                    raise ModelFileError(
                        f"{path}: member {name!r} holds Python objects; model files hold "
                        "numbers only and are never unpickled"
                    )
                buf.seek(0)
                out[name[:-4]] = np.lib.format.read_array(buf, allow_pickle=False)
    except ModelFileError:
        raise
    except Exception as err:  # damaged zip or npy: zipfile and numpy raise many kinds
        raise ModelFileError(
            f"{path}: not a readable model file ({type(err).__name__}: {err})"
        ) from err
    return out


def _inflate(path: Path, z: zipfile.ZipFile, info: zipfile.ZipInfo, limit: int) -> bytes:
    """A member's bytes, inflated in bounded chunks: more than ``limit`` (its declared
    size, within the file's budget) is refused as soon as it shows, so a member whose
    header lies about its size costs at most ``limit`` bytes. The CRC-32 is checked."""
    parts, n = [], 0
    with z.open(info) as f:  # ZipExtFile checks the CRC-32 at the end of the member
        while chunk := f.read(min(_CHUNK, limit - n + 1)):
            n += len(chunk)
            if n > limit:
                raise ModelFileError(
                    f"{path}: member {info.filename!r} inflates beyond the {limit} bytes "
                    "it may hold; refused"
                )
            parts.append(chunk)
    return b"".join(parts)


def load_detector(path: str | os.PathLike, cls):
    path = Path(path)
    if not path.is_file():
        raise ModelFileError(f"{path}: no such model file")
    contents = _read_members(path)
    meta = _read_metadata(path, contents)
    if meta["class"] != cls.__name__:
        raise ModelFileError(f"{path}: holds a {meta['class']}, not a {cls.__name__}")
    missing = [n for n in _ARRAYS if n not in contents]
    extra = sorted(set(contents) - set(_ARRAYS) - {"metadata"})
    if missing or extra:
        raise ModelFileError(f"{path}: arrays missing {missing} or unexpected {extra}")
    header = {k: meta[k] for k in ("class", "params", "learned")}
    if _digest(header, contents) != meta["sha256"]:
        raise ModelFileError(
            f"{path}: checksum mismatch: the file was altered or damaged (parameters or arrays)"
        )
    params, learned = meta["params"], meta["learned"]
    if not isinstance(params, dict) or set(params) != set(cls._param_names):
        raise ModelFileError(f"{path}: parameters {sorted(params)} do not match {cls.__name__}")
    try:
        model = cls(**params)
        model._check_params()
        _restore(path, model, contents, learned)
        model._check_loaded()
    except ModelError as err:
        if isinstance(err, ModelFileError):
            raise
        raise ModelFileError(f"{path}: invalid model ({err})") from err
    return model


def _read_metadata(path: Path, contents: dict[str, np.ndarray]) -> dict:
    raw = contents.get("metadata")
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise ModelFileError(f"{path}: no metadata entry; not a robot_app model file")
    try:
        meta = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as err:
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
    if not isinstance(meta["class"], str) or not isinstance(meta["learned"], dict):
        raise ModelFileError(f"{path}: metadata is malformed")
    return meta


def _mixture(path: Path, w, mu, var, what: str) -> SphericalMixture:
    c = w.shape[0] if w.ndim == 1 else -1
    ok = (
        c >= 1
        and mu.ndim == 2
        and mu.shape[0] == c
        and mu.shape[1] >= 1
        and var.shape == (c,)
        and all(x.dtype == np.float64 for x in (w, mu, var))
        and np.isfinite(mu).all()
        and np.isfinite(var).all()
        and np.all(var > 0)
        and np.isfinite(w).all()
        and np.all(w > 0)
        and abs(float(w.sum()) - 1.0) < 1e-6
    )
    if not ok:
        raise ModelFileError(f"{path}: {what} mixture arrays are inconsistent or invalid")
    return SphericalMixture(weights=w, means=mu, variances=var)


def _restore(path: Path, model, a: dict[str, np.ndarray], learned: dict) -> None:
    if set(learned) - set(_LEARNED_INTS) - set(_LEARNED_WINDOWS) or set(_REQUIRED_INTS) - set(
        learned
    ):
        raise ModelFileError(f"{path}: unexpected learned attributes {sorted(learned)}")
    for k in _LEARNED_INTS:
        if k not in learned:
            continue
        v = learned[k]
        if not isinstance(v, int) or isinstance(v, bool) or v < 1:
            raise ModelFileError(f"{path}: learned attribute {k} is not a positive integer")
        setattr(model, k, v)
    for k in _LEARNED_WINDOWS:
        if k in learned:
            v = learned[k]
            try:
                setattr(model, k, _windows(v))
            except (TypeError, IndexError, KeyError) as err:
                raise ModelFileError(f"{path}: learned {k} {v!r} is not a window") from err
    full = _mixture(path, a["weights"], a["means"], a["variances"], "the")
    comps = a["fold_components"]
    if comps.dtype != np.int64 or comps.ndim != 1 or comps.size < 1 or np.any(comps < 1):
        raise ModelFileError(f"{path}: fold component counts are invalid")
    fw, fm, fv = a["fold_weights"], a["fold_means"], a["fold_variances"]
    if fw.ndim != 1 or fw.shape[0] != int(comps.sum()) or fm.ndim != 2 or fv.ndim != 1:
        raise ModelFileError(f"{path}: fold mixture arrays do not match their counts")
    edges = np.concatenate([[0], np.cumsum(comps)])
    folds = [
        _mixture(path, fw[i:j], fm[i:j], fv[i:j], f"fold {k}")
        for k, (i, j) in enumerate(itertools.pairwise(edges))
    ]
    ref, zone_ref, fold = (
        a["calibration_log_likelihood"],
        a["calibration_zone_log_likelihood"],
        a["calibration_fold"],
    )
    k_feats = full.means.shape[1]
    n_zones = learned["n_zones_"]
    if (
        learned["n_components_"] != full.n_components
        or any(f.means.shape[1] != k_feats for f in folds)
        or ref.ndim != 1
        or ref.dtype != np.float64
        or zone_ref.dtype != np.float64
        or zone_ref.shape != (ref.shape[0], n_zones)
        or fold.dtype != np.int64
        or fold.shape != ref.shape
        or not np.isfinite(ref).all()
        or not np.isfinite(zone_ref).all()
        or set(np.unique(fold).tolist()) != set(range(len(folds)))
        or ref.shape[0] > learned["n_frames_"]
    ):
        raise ModelFileError(f"{path}: calibration arrays do not match the mixtures")
    center, scale, stat = a["fold_zone_center"], a["fold_zone_scale"], a["calibration_statistic"]
    if (
        center.shape != (len(folds), n_zones)
        or scale.shape != center.shape
        or stat.shape != ref.shape
        or any(x.dtype != np.float64 for x in (center, scale, stat))
        or not (np.isfinite(center).all() and np.isfinite(scale).all() and np.isfinite(stat).all())
        or not np.all(scale > 0)
    ):
        raise ModelFileError(f"{path}: the frame statistic's arrays are invalid")
    tried, aics, crit = a["components_tried"], a["aic"], a["criterion"]
    if (
        tried.ndim != 1
        or tried.dtype != np.int64
        or aics.shape != tried.shape
        or crit.shape != tried.shape
        or aics.dtype != np.float64
        or crit.dtype != np.float64
        or full.n_components not in tried.tolist()
    ):
        raise ModelFileError(f"{path}: the component sweep arrays are invalid")
    model.mixture_ = full
    model.fold_mixtures_ = folds
    model.fold_components_ = comps
    model.calibration_log_likelihood_ = ref
    model.calibration_zone_log_likelihood_ = zone_ref
    model.calibration_fold_ = fold
    model.fold_zone_center_ = center
    model.fold_zone_scale_ = scale
    model.calibration_statistic_ = stat
    model.components_tried_ = tried
    model.aic_ = aics
    model.criterion_ = crit
    groups = model._groups()
    total = groups * math.ceil(k_feats / groups) if isinstance(groups, int) else sum(groups)
    if total != k_feats:
        raise ModelFileError(f"{path}: {k_feats} features do not match the zones {groups}")
