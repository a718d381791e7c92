"""Field validation for every input format (scenario, synthesis config, gain file, trajectory and graph
settings, constructor arguments), ROS-free.

A :class:`Fields` reads one mapping of a file. Every problem raises the caller's error class (a
``ValueError`` subclass, built from one message) as ``"<source>: <path.to.field>: <problem>"``, e.g.
``scenarios/x.yaml: followers[2].pose: expected [x, y, heading] (m, m, rad), got [0, 1]``; with no
source (values that do not come from a file) the message starts at the field.

Every YAML file is read by :class:`YamlLoader` (:func:`load_yaml`, :func:`parse_yaml`): YAML 1.2's
core schema for booleans and numbers, where ``yaml.safe_load`` reads YAML 1.1 (``1e-9`` is a
number, not a string; ``on``, ``off``, ``yes``, ``no`` are strings, not booleans; ``012`` is 12,
not octal 10; ``1:30`` is a string, not 90; ``1_000`` stays 1000), and a key given twice in one mapping is refused with
both lines.
"""

from __future__ import annotations

import difflib
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Literal, NoReturn, overload

import numpy as np
import yaml

from cmas_common.resources import ResourceError, resolve_path

__all__ = [
    "MISSING",
    "DuplicateKeyError",
    "FieldError",
    "Fields",
    "YamlLoader",
    "field_error",
    "load_yaml",
    "parse_yaml",
    "read_text",
    "read_yaml",
]


class FieldError(ValueError):
    """Bad input, named by source and field; the default error class of :class:`Fields`."""


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


#: The default of a getter whose key is required: an absent key is an error ("missing").
MISSING: Any = _Missing()

_NUMBER_TYPES = (int, float, np.integer, np.floating)


def field_error(error: type[ValueError], source: str, name: str, problem: str) -> ValueError:
    """``error("<source>: <name>: <problem>")``; an empty source is left out, an empty name is
    ``<top level>``."""
    parts = ([source] if source else []) + [name or "<top level>", problem]
    return error(": ".join(parts))


def read_text(path: str | Path, error: type[ValueError] = FieldError) -> str:
    """The text (UTF-8) of the file ``path``; a missing or unreadable file, or one that is not text,
    is ``error("<path>: file: ...")``."""
    try:
        return Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise field_error(error, str(path), "file", "not found") from None
    except OSError as exc:
        raise field_error(error, str(path), "file", f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise field_error(
            error, str(path), "file", f"not UTF-8 text (byte {exc.start} is 0x{exc.object[exc.start]:02x})"
        ) from None


def read_json(path: str | Path, error: type[ValueError] = FieldError) -> Any:
    """The parsed JSON of the file ``path`` (:func:`read_text`); text that is not JSON is
    ``error("<path>: line N: not valid JSON (...)")``."""
    try:
        return json.loads(read_text(path, error))
    except json.JSONDecodeError as exc:
        raise field_error(error, str(path), f"line {exc.lineno}", f"not valid JSON ({exc.msg})") from None


_MERGE_TAG = "tag:yaml.org,2002:merge"


class DuplicateKeyError(yaml.constructor.ConstructorError):
    """A key given twice in one mapping of a YAML document; ``path`` names the key's field
    (``reference.radius``, ``followers[2].id``), ``lines`` the two lines (1-based)."""

    def __init__(self, path: str, key: Any, lines: tuple[int, int], mark: Any):
        problem = f"key {key!r} appears twice: lines {lines[0]} and {lines[1]}"
        super().__init__(None, None, problem, mark)
        self.path, self.key, self.lines = path, key, lines


class YamlLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with YAML 1.2's core schema for plain booleans, integers and floats,
    and duplicate keys refused (:class:`DuplicateKeyError`).

    - booleans: ``true``, ``True``, ``TRUE``, ``false``, ``False``, ``FALSE`` only (YAML 1.1's
      ``yes``, ``no``, ``on``, ``off``, ``y``, ``n`` are strings);
    - integers: ``[-+]?[0-9]+`` (decimal, ``012`` is 12), ``0o17`` (octal), ``0x1F`` (hex), with
      ``_`` between digits as YAML 1.1 allows (``1_000``); no ``0b``, no base 60 (``1:30`` is a
      string);
    - floats: ``1.5``, ``1e-9``, ``-2.5E+3``, ``.5``, ``1.``, ``.inf``, ``-.inf``, ``.nan``
      (YAML 1.1 needs a dot and a signed exponent: its ``1e-9`` is a string).

    Nulls, timestamps, merge keys (``<<``) and everything else are SafeLoader's. Numbers written
    as both YAML versions read them (``0.2``, ``1.0e+300``, ``62.83``, ``5``) read the same."""

    yaml_implicit_resolvers = {
        first: [(tag, regexp) for tag, regexp in resolvers if tag.rsplit(":", 1)[-1] not in ("bool", "int", "float")]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    def construct_yaml_int(self, node: yaml.ScalarNode) -> int:
        value = str(self.construct_scalar(node)).replace("_", "")
        sign = -1 if value.startswith("-") else 1
        digits = value.lstrip("+-")
        if digits.startswith("0o"):
            return sign * int(digits[2:], 8)
        if digits.startswith("0x"):
            return sign * int(digits[2:], 16)
        return sign * int(digits, 10)

    def construct_document(self, node: yaml.Node) -> Any:
        _refuse_duplicate_keys(self, node, "", set())
        return super().construct_document(node)


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:bool", re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF")
)
YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:int", re.compile(r"^(?:[-+]?[0-9]+(?:_[0-9]+)*|0o[0-7]+|0x[0-9a-fA-F]+)$"), list("-+0123456789")
)
YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(
        r"^(?:[-+]?(?:\.[0-9]+(?:_[0-9]+)*|[0-9]+(?:_[0-9]+)*(?:\.(?:[0-9]+(?:_[0-9]+)*)?)?)(?:[eE][-+]?[0-9]+)?"
        r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"
    ),
    list("-+0123456789."),
)
YamlLoader.add_constructor("tag:yaml.org,2002:int", YamlLoader.construct_yaml_int)


def _refuse_duplicate_keys(loader: YamlLoader, node: yaml.Node, path: str, seen: set[int]) -> None:
    """Raise :class:`DuplicateKeyError` for the first mapping under ``node`` (named ``path``) that
    gives one key twice (merged keys ``<<`` may be given again: the mapping's own win)."""
    if id(node) in seen:  # an alias of a node already checked
        return
    seen.add(id(node))
    if isinstance(node, yaml.MappingNode):
        lines: dict[Any, int] = {}
        for key_node, value_node in node.value:
            name = path
            if key_node.tag != _MERGE_TAG and isinstance(key_node, yaml.ScalarNode):
                key = loader.construct_object(key_node)
                name = f"{path}.{key}" if path else str(key)
                line = key_node.start_mark.line + 1
                if key in lines:
                    raise DuplicateKeyError(name, key, (lines[key], line), key_node.start_mark)
                lines[key] = line
            _refuse_duplicate_keys(loader, value_node, name, seen)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _refuse_duplicate_keys(loader, item, f"{path}[{i}]", seen)


def load_yaml(text: str) -> Any:
    """The YAML document ``text`` as :class:`YamlLoader` reads it (``yaml.YAMLError`` if invalid)."""
    return yaml.load(text, Loader=YamlLoader)  # noqa: S506 (a SafeLoader)


def parse_yaml(text: str, source: str, error: type[ValueError] = FieldError) -> Any:
    """The YAML document ``text`` of the file ``source`` (:func:`load_yaml`); invalid YAML is
    ``error("<source>: line N: not valid YAML (...)")``, a key given twice ``error("<source>:
    <path.to.key>: key 'k' appears twice: lines A and B")``."""
    try:
        return load_yaml(text)
    except DuplicateKeyError as exc:
        raise field_error(error, source, exc.path, str(exc.problem)) from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "YAML"
        raise field_error(error, source, where, f"not valid YAML ({getattr(exc, 'problem', exc)})") from None


def read_yaml(path: str | Path, error: type[ValueError] = FieldError) -> Any:
    """:func:`read_text` of ``path``, then :func:`parse_yaml`."""
    return parse_yaml(read_text(path, error), str(path), error)


def _listing(keys: Iterable[Any]) -> list[str]:
    """Keys as text, in their given order (a set is sorted)."""
    names = [str(k) for k in keys]
    return sorted(names) if isinstance(keys, (set, frozenset)) else names


def _is_number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, _NUMBER_TYPES) and math.isfinite(value)


def _shape_text(shape: tuple[int, ...]) -> str:
    """``(3, 2)`` -> ``a list of 3 lists of 2 numbers``."""
    inner = f"{shape[-1]} numbers"
    for n in reversed(shape[:-1]):
        inner = f"{n} lists of {inner}"
    return f"a list of {inner}"


def _shown(value: Any) -> str:
    """A value as an error message shows it: a number as ``:g`` writes it where that is exact
    (``1e+09``, not ``1000000000.0``), else as ``repr`` (``100.0000001``, ``'fast'``)."""
    if isinstance(value, _NUMBER_TYPES) and not isinstance(value, bool):
        short = f"{value:g}"
        if float(short) == value or not math.isfinite(value):
            return short
    return repr(value)


def _wanted(positive: bool, nonnegative: bool, minimum: float | None, maximum: float | None, unit: str) -> str:
    """What :meth:`Fields.number` expects, in words: ``a positive number``, ``a number >= 0``,
    ``a positive number up to 100 m/s``, ``a number in 0..1000``, ``a number in -1e+06..1e+06 m``."""
    unit = f" {unit}" if unit else ""
    if minimum is None and maximum is None:
        return "a positive number" if positive else "a number >= 0" if nonnegative else "a finite number"
    if positive and (minimum is None or minimum <= 0):
        return f"a positive number up to {maximum:g}{unit}" if maximum is not None else "a positive number"
    low = 0.0 if nonnegative and (minimum is None or minimum < 0) else minimum
    if maximum is None:
        return f"a number >= {low:g}{unit}"
    if low is None:
        return f"a number <= {maximum:g}{unit}"
    return f"a number in {low:g}..{maximum:g}{unit}"


class Fields:
    """Typed, named access to one mapping ``data`` found at ``where`` in ``source``.

    ``allowed`` (if given) and ``required`` are checked at once: an unknown key (with the nearest
    allowed one as a hint) or a missing one is an error. Getters take the key and a default; without
    a default (``MISSING``) the key is required. Errors are ``error`` (default :class:`FieldError`).
    ``limit`` (if given) bounds the magnitude of every number read through these fields and the
    mappings below them whose getter gives no range of its own (``minimum``, ``maximum``).
    """

    def __init__(
        self,
        source: str,
        where: str,
        data: Any,
        *,
        allowed: Iterable[Any] | None = None,
        required: Iterable[Any] = (),
        error: type[ValueError] = FieldError,
        limit: float | None = None,
    ):
        self.source, self.where, self.error, self.limit = str(source), where, error, limit
        if not isinstance(data, Mapping):
            self.fail("", f"expected a mapping, got {type(data).__name__}")
        self.data: Mapping[Any, Any] = data
        if allowed is not None or required:
            self.expect_keys(allowed, required)

    @classmethod
    def arguments(cls, error: type[ValueError] = FieldError, **values: Any) -> Fields:
        """A function's keyword arguments as fields named by their keywords (no source)."""
        return cls("", "", values, error=error)

    # -- names and errors ----------------------------------------------------------------------

    def name(self, key: Any) -> str:
        """The path of ``key`` in the file: ``where.key`` (``where`` itself for the key "")."""
        key = str(key)
        return f"{self.where}.{key}" if self.where and key else (self.where or key)

    def fail(self, key: Any, problem: str) -> NoReturn:
        """Raise the error for the field ``key`` ("" for this mapping itself)."""
        raise field_error(self.error, self.source, self.name(key), problem)

    def unknown(self, key: Any, allowed: Iterable[Any], kind: str = "key") -> NoReturn:
        """Raise "unknown <kind>" for ``key``, with the nearest of ``allowed`` as a hint."""
        names = _listing(allowed)
        near = difflib.get_close_matches(str(key), names, n=1)
        hint = f" (did you mean '{near[0]}'?)" if near else ""
        self.fail(key, f"unknown {kind}{hint}; allowed: {', '.join(names)}")

    def expect_keys(self, allowed: Iterable[Any] | None, required: Iterable[Any] = ()) -> None:
        """Refuse the first key not in ``allowed`` (None: any key), then the first missing one."""
        if allowed is not None:
            allowed = allowed if isinstance(allowed, (set, frozenset)) else list(allowed)
            for key in self.data:
                if key not in allowed:
                    self.unknown(key, allowed)
        for key in sorted(required, key=str) if isinstance(required, (set, frozenset)) else required:
            if key not in self.data:
                self.fail(key, "missing")

    def __contains__(self, key: Any) -> bool:
        return key in self.data

    def get(self, key: Any, default: Any = MISSING) -> Any:
        """The raw value of ``key``; ``default`` when absent (absent without a default: "missing")."""
        if key in self.data:
            return self.data[key]
        if default is MISSING:
            self.fail(key, "missing")
        return default

    # -- getters --------------------------------------------------------------------------------

    @overload
    def number(
        self,
        key: Any,
        default: Any = ...,
        *,
        positive: bool = ...,
        nonnegative: bool = ...,
        allow_none: Literal[False] = ...,
        minimum: float | None = ...,
        maximum: float | None = ...,
        unit: str = ...,
    ) -> float: ...

    @overload
    def number(
        self,
        key: Any,
        default: Any = ...,
        *,
        positive: bool = ...,
        nonnegative: bool = ...,
        allow_none: Literal[True],
        minimum: float | None = ...,
        maximum: float | None = ...,
        unit: str = ...,
    ) -> float | None: ...

    def number(
        self,
        key: Any,
        default: Any = MISSING,
        *,
        positive: bool = False,
        nonnegative: bool = False,
        allow_none: bool = False,
        minimum: float | None = None,
        maximum: float | None = None,
        unit: str = "",
    ) -> float | None:
        """A finite number (bools are not numbers), > 0 if ``positive``, >= 0 if ``nonnegative``,
        within ``minimum``..``maximum`` (inclusive; ``unit`` names their unit in the message); None
        for a null value if ``allow_none``. Without a range, the fields' ``limit`` bounds its
        magnitude."""
        value = self.get(key, default)
        if value is None and allow_none:
            return None
        if minimum is None and maximum is None and self.limit is not None:
            maximum, minimum = self.limit, (None if positive or nonnegative else -self.limit)
        low = 0.0 if positive or nonnegative else -math.inf
        low = max(low, -math.inf if minimum is None else minimum)
        high = math.inf if maximum is None else maximum
        if not _is_number(value) or not low <= value <= high or (positive and value <= 0):
            self.fail(key, f"expected {_wanted(positive, nonnegative, minimum, maximum, unit)}, got {_shown(value)}")
        return float(value)

    def integer(
        self, key: Any, default: Any = MISSING, *, minimum: int | None = None, maximum: int | None = None
    ) -> int:
        """A whole number (``3``, also ``3.0``; bools are not numbers) within ``minimum``..``maximum``."""
        value = self.get(key, default)
        low = -math.inf if minimum is None else minimum
        high = math.inf if maximum is None else maximum
        if not (_is_number(value) and float(value).is_integer() and low <= value <= high):
            bounds = {(False, False): f" in {minimum}..{maximum}", (False, True): f" >= {minimum}"}
            bounds[(True, False)] = f" <= {maximum}"
            wanted = bounds.get((minimum is None, maximum is None), "")
            self.fail(key, f"expected a whole number{wanted}, got {value!r}")
        return int(value)

    def text(self, key: Any, default: Any = MISSING, *, choices: Sequence[str] | None = None) -> str:
        """A non-empty string; one of ``choices`` if given."""
        value = self.get(key, default)
        if choices is not None:
            if not isinstance(value, str) or value not in choices:
                self.fail(key, f"expected one of {', '.join(choices)}, got {value!r}")
        elif not isinstance(value, str) or not value:
            self.fail(key, f"expected a non-empty string, got {value!r}")
        return value

    def strings(self, key: Any, default: Any = MISSING, *, nonempty: bool = False) -> list[str]:
        """A list of strings (at least one if ``nonempty``)."""
        value = self.get(key, default)
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value) or (nonempty and not value):
            self.fail(key, f"expected a {'non-empty ' if nonempty else ''}list of strings, got {value!r}")
        return list(value)

    def boolean(self, key: Any, default: Any = MISSING) -> bool:
        """true or false."""
        value = self.get(key, default)
        if not isinstance(value, (bool, np.bool_)):
            self.fail(key, f"expected true or false, got {value!r}")
        return bool(value)

    def pose(
        self, key: Any, default: Any = MISSING, *, reach: float | None = None, turns: float | None = None
    ) -> tuple[float, float, float]:
        """A planar pose [x, y, heading] (m, m, rad) of finite numbers, x and y within
        -``reach``..``reach`` m and the heading within -``turns``..``turns`` rad if given; a number
        out of range is named by its index (``pose[0]``)."""
        value = self.get(key, default)
        if not isinstance(value, (list, tuple)) or len(value) != 3 or not all(_is_number(v) for v in value):
            self.fail(key, f"expected [x, y, heading] (m, m, rad), got {value!r}")
        for i, (bound, what) in enumerate(((reach, "m (x)"), (reach, "m (y)"), (turns, "rad (heading)"))):
            if bound is not None and not -bound <= value[i] <= bound:
                self.fail(f"{key}[{i}]", f"expected a number in {-bound:g}..{bound:g} {what}, got {value[i]!r}")
        return (float(value[0]), float(value[1]), float(value[2]))

    def array(self, key: Any, shape: tuple[int, ...], default: Any = MISSING) -> np.ndarray:
        """Nested lists of finite numbers of exactly ``shape``, as a float array; a bad entry is
        named by its index, e.g. ``F[3][1][0]``."""

        def walk(value: Any, depth: int, name: str) -> Any:
            if depth == len(shape):
                if not _is_number(value):
                    raise field_error(self.error, self.source, name, f"expected a finite number, got {value!r}")
                return float(value)
            if isinstance(value, np.ndarray):
                value = value.tolist()
            if not isinstance(value, (list, tuple)) or len(value) != shape[depth]:
                got = f"a list of {len(value)}" if isinstance(value, (list, tuple)) else repr(value)[:40]
                rest = shape[depth:]
                raise field_error(
                    self.error, self.source, name, f"expected shape {rest} ({_shape_text(rest)}), got {got}"
                )
            return [walk(v, depth + 1, f"{name}[{i}]") for i, v in enumerate(value)]

        return np.array(walk(self.get(key, default), 0, self.name(key)), dtype=float).reshape(shape)

    def named_numbers(
        self, key: Any, names: Sequence[str], *, positive: bool = False, nonnegative: bool = False
    ) -> np.ndarray:
        """A mapping with exactly the keys ``names`` to numbers, as an array in that order."""
        section = self.mapping(key, allowed=names, required=names)
        return np.array([section.number(n, positive=positive, nonnegative=nonnegative) for n in names])

    def path(
        self, key: Any, default: Any = MISSING, *, anchor: Path | None = None, allow_none: bool = False
    ) -> Path | None:
        """A file path as :func:`cmas_common.resources.resolve_path` reads it (``package://pkg/path``,
        or relative to ``anchor``), absolute; None for a null value if ``allow_none``."""
        value = self.get(key, default)
        if value is None and allow_none:
            return None
        if not isinstance(value, str) or not value:
            self.fail(key, f"expected a file path (or package://<package>/<path>), got {value!r}")
        try:
            return resolve_path(value, anchor)
        except ResourceError as exc:
            self.fail(key, str(exc))

    def mapping(
        self, key: Any, default: Any = MISSING, *, allowed: Iterable[Any] | None = None, required: Iterable[Any] = ()
    ) -> Fields:
        """The mapping at ``key`` as Fields (a null value counts as absent when a default is given)."""
        value = self.get(key, default)
        if value is None and default is not MISSING:
            value = default
        return Fields(
            self.source, self.name(key), value, allowed=allowed, required=required, error=self.error, limit=self.limit
        )

    def mappings(
        self, key: Any, default: Any = MISSING, *, allowed: Iterable[Any] | None = None, required: Iterable[Any] = ()
    ) -> list[Fields]:
        """The list of mappings at ``key``, each as Fields named ``key[i]``."""
        value = self.get(key, default)
        if not isinstance(value, list):
            self.fail(key, f"expected a list, got {type(value).__name__}")
        return [
            Fields(
                self.source,
                f"{self.name(key)}[{i}]",
                item,
                allowed=allowed,
                required=required,
                error=self.error,
                limit=self.limit,
            )
            for i, item in enumerate(value)
        ]
