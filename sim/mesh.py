"""Triangle meshes from STL and OBJ files, placed in a world as solids.

``load_triangles(path)`` reads the file with trimesh (``trimesh.load_mesh`` on the bytes,
the format from the file's suffix; no processing, so the triangles are the file's) and
returns ``(m, 3, 3)`` float64 vertices; ``place(triangles, x, y, yaw_deg, scale, z_m)``
moves them into world coordinates. Every failure is a ``ConfigError`` naming the file:
unreadable, too large, not a mesh, empty, non-finite vertices, or more than
``MAX_TRIANGLES`` triangles.
"""

from __future__ import annotations

import io
import logging
import math
from pathlib import Path

import numpy as np

from drivers.errors import ConfigError
from drivers.schema import read_bytes

log = logging.getLogger(__name__)

MAX_TRIANGLES = 200_000
MAX_FILE_BYTES = 64_000_000
FORMATS = {".stl": "stl", ".obj": "obj"}


def load_triangles(path: str | Path, where: str = "") -> np.ndarray:
    """The triangles ``(m, 3, 3)`` float64 of the STL or OBJ file ``path``, as stored.

    ``where``: what refers to the file (e.g. ``"world.yaml: obstacles[2].file"``), for the
    error messages.
    """
    path = Path(path)
    prefix = f"{where}: " if where else ""
    kind = FORMATS.get(path.suffix.lower())
    if kind is None:
        raise ConfigError(
            f"{prefix}{path}: a mesh must be an STL or OBJ file ({', '.join(FORMATS)})"
        )
    raw = read_bytes(path, "mesh file", max_bytes=MAX_FILE_BYTES, where=where)
    _check_format(raw, kind, prefix, path)
    import trimesh  # imported here: only worlds with meshes need it

    try:
        mesh = trimesh.load_mesh(io.BytesIO(raw), file_type=kind, process=False)
        tri = np.asarray(mesh.triangles, dtype=np.float64)
    except Exception as err:  # trimesh raises many kinds on malformed files
        raise ConfigError(f"{prefix}{path}: not a readable {kind.upper()} mesh: {err}") from err
    return _checked(tri.reshape(-1, 3, 3) if tri.size else tri.reshape(0, 3, 3), prefix, path)


def _check_format(raw: bytes, kind: str, prefix: str, path: Path) -> None:
    """Refuse what trimesh would guess at (it may fall back to optional text decoders)."""
    if kind == "stl":
        if len(raw) >= 84:
            n = int.from_bytes(raw[80:84], "little")
            if len(raw) == 84 + 50 * n:
                return  # binary STL of n triangles
        if raw.lstrip()[:5].lower() == b"solid" and _is_text(raw):
            return  # ASCII STL
        raise ConfigError(
            f"{prefix}{path}: not an STL file (neither a binary STL whose size matches its "
            f"triangle count, nor ASCII text starting with 'solid')"
        )
    if not _is_text(raw):
        raise ConfigError(f"{prefix}{path}: not an OBJ file (not UTF-8 text)")


def _is_text(raw: bytes) -> bool:
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return b"\x00" not in raw


def _checked(tri: np.ndarray, prefix: str, path: Path) -> np.ndarray:
    if tri.shape[0] == 0:
        raise ConfigError(f"{prefix}{path}: the mesh has no triangles")
    if tri.shape[0] > MAX_TRIANGLES:
        raise ConfigError(
            f"{prefix}{path}: the mesh has {tri.shape[0]} triangles; at most "
            f"{MAX_TRIANGLES} are allowed (simplify it)"
        )
    if not np.isfinite(tri).all():
        bad = int(np.flatnonzero(~np.isfinite(tri).all(axis=(1, 2)))[0])
        raise ConfigError(f"{prefix}{path}: triangle {bad} has a non-finite vertex")
    log.debug("%s: %d triangles", path, tri.shape[0])
    return tri


def place(
    triangles: np.ndarray,
    x: float,
    y: float,
    yaw_deg: float = 0.0,
    scale: float = 1.0,
    z_m: float = 0.0,
) -> np.ndarray:
    """``triangles (m, 3, 3)`` scaled, turned by ``yaw_deg`` about z, moved to
    ``(x, y, z_m)``: world coordinates, float64."""
    a = math.radians(yaw_deg)
    c, s = math.cos(a), math.sin(a)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) * scale
    return triangles @ rot.T + np.array([x, y, z_m])
