"""Strict YAML reading: every error names the file, the key path and what was needed.

Two layers, used by the simulator's world files and the application's configs alike:

- ``load_yaml(path, what="world file")``: the file's text through ``yaml.safe_load``
  (never code from data), refusing what YAML would otherwise accept quietly: duplicate
  keys (YAML keeps the last), files that are not UTF-8 text (binary), files larger than
  ``max_bytes`` (1 MB by default), aliases that expand the document to more than
  ``MAX_YAML_NODES`` nodes (or than it has characters, if more; a "billion laughs" is a
  few hundred bytes) or refer to themselves, collections nested deeper than
  ``MAX_YAML_DEPTH`` (refused while scanning, before the parser's cost grows with the
  depth) and integers of more than ``MAX_INT_DIGITS`` digits. Every failure is a
  ``ConfigError`` naming the file.
- ``Reader(data, where, path)``: reads one mapping key by key with types and ranges;
  ``done()`` refuses keys nobody asked for. The messages explain YAML 1.1's surprises:
  ``3e-2`` (no dot) is text, ``yes``/``no``/``on``/``off`` are booleans. An integer
  key without its own ``max`` is bounded by ``INT_LIMIT``.
- ``name_problem(name)`` / ``check_name(name, where)``: the one rule for a name from a
  file that becomes a file name (a sensor's ``models/<name>.npz``): 1-64 bytes of UTF-8,
  no slash, backslash or control character (NUL, newline), not ``.`` or ``..``.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import yaml

from drivers.errors import ConfigError

MAX_YAML_BYTES = 1_000_000
# after expanding aliases; the largest shipped file has ~200. A text of more characters
# may have as many nodes (a node takes at least one): one without aliases always passes
MAX_YAML_NODES = 100_000
# the deepest shipped file nests 5 levels; a config is read by people
MAX_YAML_DEPTH = 32
# the longest integer a text may write out: Python refuses to parse more than 4300 digits
# (ValueError); a longer one is refused here, naming the key (beyond float range, 309
# digits, the Reader refuses it as no number)
MAX_INT_DIGITS = 1000
# an integer key with no max of its own: beyond this no count, seed or size makes sense,
# and arithmetic with floats would overflow
INT_LIMIT = 2**63 - 1
MAX_NAME_BYTES = 64

# YAML 1.1 (PyYAML) needs a dot in a float: "3e-2" and "1E5" are read as strings
_NUMBER_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_BOOL_HINT = "(YAML 1.1 reads yes/no/on/off/true/false as booleans: quote it)"


class _StrictLoader(yaml.SafeLoader):
    """``SafeLoader`` that refuses a key given twice in one mapping, and nesting deeper
    than ``MAX_YAML_DEPTH`` as soon as the scanner meets it."""

    def fetch_flow_collection_start(self, TokenClass) -> None:
        if self.flow_level + len(self.indents) >= MAX_YAML_DEPTH:
            self._too_deep()
        super().fetch_flow_collection_start(TokenClass)

    def add_indent(self, column: int) -> bool:
        added = super().add_indent(column)
        if added and self.flow_level + len(self.indents) > MAX_YAML_DEPTH:
            self._too_deep()
        return added

    def _too_deep(self) -> None:
        raise yaml.scanner.ScannerError(
            None,
            None,
            f"collections nested deeper than {MAX_YAML_DEPTH} levels; a config is not that "
            "deep (a damaged or hostile file?)",
            self.get_mark(),
        )

    def construct_mapping(self, node: yaml.Node, deep: bool = False) -> dict:
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue  # "<<: *base" then overriding a key is what merges are for
                key = self.construct_object(key_node, deep=True)
                try:
                    first = seen.setdefault(key, key_node.start_mark)
                except TypeError:
                    continue  # unhashable: the base class raises its own clear error
                if first is not key_node.start_mark:
                    raise yaml.constructor.ConstructorError(
                        None,
                        None,
                        f"duplicate key {key!r} (first given on line {first.line + 1})",
                        key_node.start_mark,
                    )
        return super().construct_mapping(node, deep=deep)


def read_bytes(path: str | Path, what: str, *, max_bytes: int, where: str = "") -> bytes:
    """The bytes of ``path``, refusing a file larger than ``max_bytes`` without reading
    it all; errors are ``ConfigError`` naming ``where`` (if given), the file and ``what``."""
    prefix = f"{where}: {path}" if where else f"{path}"
    try:
        with Path(path).open("rb") as fh:
            raw = fh.read(max_bytes + 1)
    except (OSError, ValueError) as err:
        raise ConfigError(f"{prefix}: cannot read {what}: {err}") from err
    if len(raw) > max_bytes:
        raise ConfigError(f"{prefix}: {what} is larger than {max_bytes} bytes; refusing it")
    return raw


def load_yaml(path: str | Path, what: str = "world file", *, max_bytes: int = MAX_YAML_BYTES):
    """The document in ``path`` (``yaml.safe_load`` semantics, duplicate keys refused).

    Raises ``ConfigError`` naming the file: unreadable, larger than ``max_bytes``, not
    UTF-8 text, or not valid YAML.
    """
    path = Path(path)
    raw = read_bytes(path, what, max_bytes=max_bytes)
    if b"\x00" in raw:
        at = raw.index(b"\x00")
        raise ConfigError(f"{path}: {what} is binary, not YAML text (NUL byte at offset {at})")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(
            f"{path}: {what} is not UTF-8 text (byte offset {err.start}); is it binary?"
        ) from err
    return parse_yaml(text, f"{path}", what)


def parse_yaml(text: str, where: str = "<text>", what: str = "world file"):
    """``text`` as one YAML document, with ``load_yaml``'s rules and errors."""
    try:
        loader = _StrictLoader(text)  # a SafeLoader subclass: no Python objects from data
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            limit = max(MAX_YAML_NODES, len(text))
            if (why := _expansion_problem(node, limit)) is not None:
                raise ConfigError(f"{where}: {what} refused: {why}")
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except yaml.YAMLError as err:
        raise ConfigError(f"{where}: {what} is not valid YAML: {_yaml_message(err)}") from err
    except RecursionError as err:
        raise ConfigError(f"{where}: {what} is nested too deeply") from err


def _expansion_problem(root: yaml.Node, limit: int) -> str | None:
    """Why the document under ``root`` is refused before it is built, or None: its
    aliases expand it to more than ``limit`` nodes, or one is inside what it names. The
    walk visits each node once (sizes are remembered), so it costs what the text holds."""
    sizes: dict[int, tuple[int, int]] = {}  # node -> (nodes, height)
    open_: set[int] = set()

    def size(node: yaml.Node, depth: int = 1, at: str = "") -> int:
        key = id(node)
        if key not in sizes:
            sizes[key] = _measure(node, depth, at)
        n, height = sizes[key]
        if depth + height - 1 > MAX_YAML_DEPTH:  # aliases nest what the scanner saw shallow
            raise _TooDeep(node)
        return n

    def _measure(node: yaml.Node, depth: int, at: str) -> tuple[int, int]:
        key = id(node)
        if key in open_:
            raise _Recursive(node)
        if depth > MAX_YAML_DEPTH:
            raise _TooDeep(node)
        open_.add(key)
        n, height = 1, 1
        if isinstance(node, yaml.ScalarNode) and node.tag == "tag:yaml.org,2002:int":
            digits = sum(c.isdigit() for c in node.value)
            if digits > MAX_INT_DIGITS:
                raise _TooLong(node, digits, at)
        if isinstance(node, yaml.SequenceNode):
            children = [(x, f"{at}[{i}]") for i, x in enumerate(node.value)]
        elif isinstance(node, yaml.MappingNode):
            children = []
            for k, v in node.value:
                name = k.value if isinstance(k, yaml.ScalarNode) else "?"
                children += [(k, at), (v, f"{at}.{name}" if at else str(name))]
        else:
            children = []
        for child, where in children:
            n += size(child, depth + 1, where)
            height = max(height, 1 + sizes[id(child)][1])
            if n > limit:
                break  # the whole is too large already; no need to count on
        open_.discard(key)
        return n, height

    try:
        n = size(root)
    except _Recursive as rec:
        line = rec.node.start_mark.line + 1
        return f"the node on line {line} contains an alias (*name) to itself"
    except _TooDeep as deep:
        line = deep.node.start_mark.line + 1
        return (
            f"its aliases (*name) nest it deeper than {MAX_YAML_DEPTH} levels (at line "
            f"{line}); write the values out"
        )
    except _TooLong as long:
        mark = long.node.start_mark
        key = f"{long.at}: " if long.at else ""
        return (
            f"{key}an integer of {long.digits} digits (at most {MAX_INT_DIGITS}; line "
            f"{mark.line + 1}, column {mark.column + 1})"
        )
    if n > limit:
        return (
            f"its aliases (*name) expand it to more than {limit} nodes "
            "(a YAML alias bomb?); write the values out"
        )
    return None


class _Recursive(Exception):
    def __init__(self, node: yaml.Node) -> None:
        self.node = node


class _TooDeep(Exception):
    def __init__(self, node: yaml.Node) -> None:
        self.node = node


class _TooLong(Exception):
    def __init__(self, node: yaml.Node, digits: int, at: str) -> None:
        self.node, self.digits, self.at = node, digits, at


def _yaml_message(err: yaml.YAMLError) -> str:
    """PyYAML's message on one line: where, what, and in what."""
    mark = getattr(err, "problem_mark", None)
    if not isinstance(err, yaml.MarkedYAMLError) or mark is None:
        return " ".join(str(err).split())
    context = f" ({err.context})" if err.context else ""
    return f"line {mark.line + 1}, column {mark.column + 1}: {err.problem}{context}"


class Reader:
    """Reads one mapping; ``done()`` refuses keys nobody asked for."""

    def __init__(self, data: Any, where: str, path: str) -> None:
        if data is None and not path:
            raise ConfigError(f"{where}: the file is empty (expected a mapping of keys)")
        if not isinstance(data, dict):
            raise ConfigError(
                f"{where}: {path or 'top level'}: expected a mapping, got {_kind(data)}"
            )
        self.data, self.where, self.path = data, where, path
        self._seen: set = set()

    def _key(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else str(key)

    def location(self, key: str) -> str:
        """``"file: path.to.key"``, for messages about the key's value."""
        return f"{self.where}: {self._key(key)}"

    def fail(self, key: str, msg: str) -> ConfigError:
        return ConfigError(f"{self.location(key)}: {msg}")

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
        if not _is_number(v):
            raise self.fail(key, f"expected a number, got {_show(v)}")
        if min is not None and v < min:
            raise self.fail(key, f"must be >= {min}, got {v}")
        if max is not None and v > max:
            raise self.fail(key, f"must be <= {max}, got {v}")
        return float(v)

    def integer(
        self, key: str, default: Any = ..., *, min: int | None = None, max: int | None = None
    ) -> int:
        v = self.raw(key, default)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"expected an integer, got {_show(v)}")
        if max is None and abs(v) > INT_LIMIT:
            raise self.fail(key, f"must be within +-{INT_LIMIT}, got {_show(v)}")
        if min is not None and v < min:
            raise self.fail(key, f"must be >= {min}, got {v}")
        if max is not None and v > max:
            raise self.fail(key, f"must be <= {max}, got {v}")
        return v

    def boolean(self, key: str, default: Any = ...) -> bool:
        v = self.raw(key, default)
        if not isinstance(v, bool):
            raise self.fail(key, f"expected true or false, got {_show(v)}")
        return v

    def name(self, key: str, default: Any = ..., *, what: str = "a name") -> str:
        """A string that becomes a file name (``check_name``'s rule)."""
        v = self.string(key, default)
        if (why := name_problem(v)) is not None:
            raise self.fail(key, f"{what} {why}, got {_show(v)}")
        return v

    def string(self, key: str, default: Any = ..., *, choices=None) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            hint = f" {_BOOL_HINT}" if isinstance(v, bool) else ""
            raise self.fail(key, f"expected a string, got {v!r}{hint}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {sorted(choices)}, got {v!r}")
        return v

    def vector(
        self,
        key: str,
        n: int | tuple[int, ...],
        default: Any = ...,
        *,
        min: float | None = None,
        max: float | None = None,
    ) -> list[float]:
        v = self.raw(key, default)
        sizes = (n,) if isinstance(n, int) else n
        if not isinstance(v, list | tuple) or len(v) not in sizes or not all(map(_is_number, v)):
            raise self.fail(
                key,
                f"expected a list of {' or '.join(map(str, sizes))} numbers, got {_show(v)}",
            )
        for x in v:
            if min is not None and x < min:
                raise self.fail(key, f"every value must be >= {min}, got {x}")
            if max is not None and x > max:
                raise self.fail(key, f"every value must be <= {max}, got {x}")
        return [float(x) for x in v]

    def points(
        self,
        key: str,
        min_points: int = 2,
        *,
        max_points: int = 10_000,
        bound: float | None = None,
    ) -> list[list[float]]:
        """A list of finite ``[x, y]`` points; ``bound``: every coordinate within +-bound."""
        v = self.raw(key)
        if not isinstance(v, list) or not min_points <= len(v) <= max_points:
            raise self.fail(key, f"expected a list of {min_points} to {max_points} [x, y] points")
        out = []
        for i, p in enumerate(v):
            if not isinstance(p, list | tuple) or len(p) != 2 or not all(map(_is_number, p)):
                raise self.fail(f"{key}[{i}]", f"expected finite [x, y], got {_show(p)}")
            if bound is not None and not all(abs(x) <= bound for x in p):
                raise self.fail(f"{key}[{i}]", f"coordinates must be within +-{bound}, got {p}")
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
        extra = sorted((k for k in self.data if k not in self._seen), key=repr)
        if extra:
            raise self.fail(
                extra[0], f"unknown key (expected one of {sorted(self._seen, key=str)})"
            )


def name_problem(name: Any) -> str | None:
    """Why ``name`` cannot become a file name inside a folder, or None. The one rule for
    every name from a config, a world or a session log that is joined to a folder."""
    if not isinstance(name, str):
        return f"must be a string, not {_kind(name)}"
    if not name:
        return "must not be empty"
    try:
        size = len(name.encode("utf-8"))
    except UnicodeEncodeError:
        return "must be valid UTF-8 text"
    if size > MAX_NAME_BYTES:
        return f"must be at most {MAX_NAME_BYTES} bytes (UTF-8)"
    if name in (".", ".."):
        return "must not be '.' or '..'"
    bad = [c for c in name if c in "/\\" or ord(c) < 0x20 or 0x7F <= ord(c) < 0xA0]
    if bad:
        return (
            f"must be 1-{MAX_NAME_BYTES} bytes without slashes, backslashes or control "
            f"characters (it has {bad[0]!r})"
        )
    return None


def check_name(name: Any, where: str, what: str = "name") -> str:
    """``name`` if it may become a file name (``name_problem``), else ``ConfigError``
    naming ``where`` (the file and key it came from)."""
    if (why := name_problem(name)) is not None:
        shown = repr(name) if len(repr(name)) <= 80 else repr(name)[:77] + "..."
        raise ConfigError(f"{where}: {what} {why}, got {shown}")
    return name


def _is_number(v: Any) -> bool:
    if isinstance(v, bool) or not isinstance(v, int | float):
        return False
    return math.isfinite(v) if isinstance(v, float) else abs(v) < 10**300


def _show(v: Any) -> str:
    """``repr(v)``, with why YAML 1.1 made it what it is when that is the surprise."""
    if isinstance(v, str) and _NUMBER_TEXT.match(v.strip()):
        if "e" in v.lower() and "." not in v:
            return (
                f"the string {v!r} (YAML 1.1 reads a number with an exponent but no dot, "
                f"like 3e-2, as text: write 3.0e-2 or 0.03)"
            )
        return f"the string {v!r} (quoted: write the number without quotes)"
    if isinstance(v, bool):
        return f"{v!r} {_BOOL_HINT}"
    if isinstance(v, float) and not math.isfinite(v):
        return f"{v!r} (must be finite)"
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


def _kind(v: Any) -> str:
    return type(v).__name__
