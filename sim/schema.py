"""Strict reading of YAML mappings: every error names the file, the key path and the need."""

from __future__ import annotations

import math
from typing import Any

from drivers.errors import ConfigError


class Reader:
    """Reads one mapping; ``done()`` refuses keys nobody asked for."""

    def __init__(self, data: Any, where: str, path: str) -> None:
        if not isinstance(data, dict):
            raise ConfigError(
                f"{where}: {path or 'top level'}: expected a mapping, got {_kind(data)}"
            )
        self.data, self.where, self.path = data, where, path
        self._seen: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def fail(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.where}: {self._key(key)}: {msg}")

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = ..., *, required: bool = False) -> Any:
        self._seen.add(key)
        if key not in self.data:
            if required or default is ...:
                raise self.fail(key, "is required")
            return default
        return self.data[key]

    def number(
        self,
        key: str,
        default: Any = ...,
        *,
        min: float | None = None,
        max: float | None = None,
        allow_none: bool = False,
    ) -> float | None:
        v = self.raw(key, default)
        if v is None and allow_none:
            return None
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise self.fail(key, f"expected a number, got {v!r}")
        if min is not None and v < min:
            raise self.fail(key, f"must be >= {min}, got {v}")
        if max is not None and v > max:
            raise self.fail(key, f"must be <= {max}, got {v}")
        return float(v)

    def integer(self, key: str, default: Any = ..., *, min: int | None = None) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"expected an integer, got {v!r}")
        if min is not None and v < min:
            raise self.fail(key, f"must be >= {min}, got {v}")
        return v

    def string(self, key: str, default: Any = ..., *, choices=None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            raise self.fail(key, f"expected a string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {sorted(choices)}, got {v!r}")
        return v

    def vector(self, key: str, n: int | tuple[int, ...], default: Any = ...) -> list[float]:
        v = self.raw(key, default)
        sizes = (n,) if isinstance(n, int) else n
        if (
            not isinstance(v, list | tuple)
            or len(v) not in sizes
            or not all(
                isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)
                for x in v
            )
        ):
            raise self.fail(
                key, f"expected a list of {' or '.join(map(str, sizes))} numbers, got {v!r}"
            )
        return [float(x) for x in v]

    def points(self, key: str, min_points: int = 2) -> list[list[float]]:
        v = self.raw(key)
        if not isinstance(v, list) or len(v) < min_points:
            raise self.fail(key, f"expected a list of at least {min_points} [x, y] points")
        out = []
        for i, p in enumerate(v):
            if (
                not isinstance(p, list | tuple)
                or len(p) != 2
                or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in p)
            ):
                raise self.fail(f"{key}[{i}]", f"expected [x, y], got {p!r}")
            out.append([float(p[0]), float(p[1])])
        return out

    def items(self, key: str) -> list[Reader]:
        v = self.raw(key, [])
        if v is None:
            return []
        if not isinstance(v, list):
            raise self.fail(key, f"expected a list, got {_kind(v)}")
        return [Reader(item, self.where, f"{self._key(key)}[{i}]") for i, item in enumerate(v)]

    def child(self, key: str) -> Reader | None:
        v = self.raw(key, None)
        return None if v is None else Reader(v, self.where, self._key(key))

    def done(self) -> None:
        extra = sorted(set(self.data) - self._seen)
        if extra:
            raise self.fail(extra[0], f"unknown key (expected one of {sorted(self._seen)})")


def _kind(v: Any) -> str:
    return type(v).__name__
