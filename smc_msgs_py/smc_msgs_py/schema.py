"""Typed, validated parameter sets: one schema for the core, the CLI and ROS.

A parameter set is a frozen dataclass whose fields are declared with :func:`param`.
Each field carries its unit, documentation and valid range; construction validates
every field and then the cross-field rules of ``check()``. The same metadata later
generates ROS parameter descriptors, so there is one schema, not two.

Bounded input: a string value is at most :data:`MAX_STRING_CHARS` characters, and an error message shows at most
:data:`SHOWN_CHARS` of a value (:func:`shown`), so a 10 MB value gets a short refusal, quickly.

Float fields accept ``numpy`` arrays too: a batch of scenarios is a parameter set
whose fields are arrays of shape ``(B,)`` (every element is range-checked).

Kinds: ``bool``, ``int``, ``float``, ``str`` and ``tuple`` (a list of strings, ``tuple[str, ...]``; a ROS string
array: joint names, topics). A list's items are distinct and not empty, at most :data:`MAX_ARRAY_ITEMS` of them,
each at most :data:`MAX_STRING_CHARS` long; ``lo``/``hi`` bound the number of items and ``choices`` the items.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Mapping
from typing import Any, TypeVar

import numpy as np

from smc_msgs_py.errors import RefusedError

__all__ = [
    "MAX_ARRAY_ITEMS",
    "MAX_STRING_CHARS",
    "SHOWN_CHARS",
    "FieldSpec",
    "ParamSet",
    "ParameterError",
    "fields_of",
    "from_mapping",
    "param",
    "parse_value",
    "replace",
    "shown",
]

MAX_STRING_CHARS = 4096
"""Longest string parameter value accepted (a Linux path is at most 4096 bytes; names and choices are short)."""
MAX_ARRAY_ITEMS = 1024
"""Most items of a list parameter (joint names, topics: tens at most)."""
SHOWN_CHARS = 60
"""Most characters of a value an error message repeats."""


def shown(value: Any) -> str:
    """``repr(value)``, cut to :data:`SHOWN_CHARS` characters with its full length said (cheap for huge values)."""
    if isinstance(value, str) and len(value) > SHOWN_CHARS:
        return f"{value[:SHOWN_CHARS]!r}... ({len(value)} characters)"
    if isinstance(value, (bytes, list, tuple)) and len(value) > SHOWN_CHARS:
        return f"{repr(value[:SHOWN_CHARS])[:SHOWN_CHARS]}... ({len(value)} items)"
    text = repr(value)
    return text if len(text) <= SHOWN_CHARS else f"{text[:SHOWN_CHARS]}... ({len(text)} characters)"


class ParameterError(RefusedError, ValueError):
    """A parameter value is of the wrong type, outside its range or inconsistent."""


@dataclasses.dataclass(frozen=True)
class FieldSpec:
    """What the schema knows of one parameter."""

    name: str
    kind: type
    default: Any
    lo: float | None
    hi: float | None
    unit: str
    doc: str
    choices: tuple[str, ...] | None
    read_only: bool

    def range_text(self) -> str:
        if self.kind is tuple:
            return _count_text(self.lo, self.hi) + (f", each one of {', '.join(self.choices)}" if self.choices else "")
        if self.choices is not None:
            return "one of " + ", ".join(self.choices)
        lo = "-inf" if self.lo is None else f"{self.lo:g}"
        hi = "inf" if self.hi is None else f"{self.hi:g}"
        return f"[{lo}, {hi}]" + (f" {self.unit}" if self.unit else "")

    def kind_text(self) -> str:
        """The kind as a refusal names it (``float``, ``a list [a, b]``)."""
        return "a list [a, b]" if self.kind is tuple else self.kind.__name__

    def description(self) -> str:
        unit = f" ({self.unit})" if self.unit else ""
        return f"{self.doc}{unit}; range {self.range_text()}"


def _count_text(lo: float | None, hi: float | None) -> str:
    """How many strings a list takes: ``1 string``, ``1 to 64 strings``, ``strings``."""
    if lo is not None and lo == hi:
        return f"{lo:g} string" + ("" if lo == 1 else "s")
    if lo is None and hi is None:
        return "a list of strings"
    return f"{0 if lo is None else lo:g} to {MAX_ARRAY_ITEMS if hi is None else hi:g} strings"


def param(
    default: Any,
    *,
    lo: float | None = None,
    hi: float | None = None,
    unit: str = "",
    doc: str = "",
    choices: Iterable[str] | None = None,
    read_only: bool = False,
) -> Any:
    """Declare a parameter field with its unit, documentation and closed range."""
    meta = {
        "lo": lo,
        "hi": hi,
        "unit": unit,
        "doc": doc,
        "choices": tuple(choices) if choices is not None else None,
        "read_only": read_only,
    }
    return dataclasses.field(default=default, metadata=meta)


T = TypeVar("T", bound="ParamSet")


@dataclasses.dataclass(frozen=True)
class ParamSet:
    """Base of every parameter set. Subclasses are frozen dataclasses."""

    def __post_init__(self) -> None:
        for spec in _fields(type(self)):
            value = getattr(self, spec.name)
            checked = _check_field(type(self).__name__, spec, value)
            if checked is not value:
                object.__setattr__(self, spec.name, checked)
        self.check()

    def check(self) -> None:
        """Cross-field rules; raise :class:`ParameterError` naming the fields."""

    def as_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}


def fields_of(cls: type[ParamSet]) -> list[FieldSpec]:
    """The schema of a parameter-set class, in declaration order."""
    return list(_fields(cls))


_FIELDS: dict[type, tuple[FieldSpec, ...]] = {}


def _fields(cls: type[ParamSet]) -> tuple[FieldSpec, ...]:
    """:func:`fields_of`, built once per class (every parameter set built validates against it)."""
    known = _FIELDS.get(cls)
    if known is None:
        known = _FIELDS[cls] = _build_fields(cls)
    return known


def _build_fields(cls: type[ParamSet]) -> tuple[FieldSpec, ...]:
    hints = _type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        kind = hints.get(f.name, type(f.default))
        out.append(
            FieldSpec(
                name=f.name,
                kind=kind,
                default=f.default,
                lo=meta.get("lo"),
                hi=meta.get("hi"),
                unit=meta.get("unit", ""),
                doc=meta.get("doc", ""),
                choices=meta.get("choices"),
                read_only=meta.get("read_only", False),
            )
        )
    return tuple(out)


def _type_hints(cls: type) -> dict[str, type]:
    names = {"float": float, "int": int, "bool": bool, "str": str, "tuple": tuple}
    out: dict[str, type] = {}
    for klass in reversed(cls.__mro__):
        for name, ann in getattr(klass, "__annotations__", {}).items():
            text = ann if isinstance(ann, str) else getattr(ann, "__name__", str(ann))
            out[name] = names.get(text.split("|")[0].split("[")[0].strip(), float)
    return out


def _check_field(owner: str, spec: FieldSpec, value: Any) -> Any:
    where = f"{owner}.{spec.name}"
    if spec.kind is bool:
        if not isinstance(value, (bool, np.bool_)):
            raise ParameterError(f"{where} = {shown(value)}: expected a boolean (true/false)")
        return bool(value)
    if spec.kind is str:
        if not isinstance(value, str):
            raise ParameterError(f"{where} = {shown(value)}: expected a string")
        if len(value) > MAX_STRING_CHARS:
            raise ParameterError(f"{where} = {shown(value)}: longer than {MAX_STRING_CHARS} characters")
        if spec.choices is not None and value not in spec.choices:
            raise ParameterError(f"{where} = {shown(value)}: accepted values are {', '.join(spec.choices)}")
        return value
    if spec.kind is tuple:
        return _check_strings(where, spec, value)
    if spec.kind is int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ParameterError(f"{where} = {shown(value)}: expected an integer in {spec.range_text()}")
        value = int(value)
        _check_range(where, spec, float(value), value)
        return value
    # float: scalar number or an array of them (batch)
    if isinstance(value, np.ndarray):
        arr = value.astype(float, copy=False)
        if not np.all(np.isfinite(arr)):
            raise ParameterError(f"{where}: non-finite value in batch array; range {spec.range_text()}")
        _check_range(where, spec, arr, value)
        return arr
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ParameterError(f"{where} = {shown(value)}: expected a number in {spec.range_text()}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{where} = {value!r}: not finite; range {spec.range_text()}")
    _check_range(where, spec, value, value)
    return value


def _check_strings(where: str, spec: FieldSpec, value: Any) -> tuple[str, ...]:
    """A list parameter's value as a tuple of strings, checked: the count, each item's length and choices."""
    if not isinstance(value, (list, tuple)) or len(value) > MAX_ARRAY_ITEMS:
        raise ParameterError(f"{where} = {shown(value)}: expected {spec.range_text()}")
    items = tuple(value)
    for item in items:
        if not isinstance(item, str):
            raise ParameterError(f"{where} = {shown(value)}: expected {spec.range_text()}; {shown(item)} is not a "
                                 "string")
        if len(item) > MAX_STRING_CHARS:
            raise ParameterError(f"{where}: item {shown(item)} longer than {MAX_STRING_CHARS} characters")
        if not item:
            raise ParameterError(f"{where} = {shown(value)}: an empty string is not an item")
        if spec.choices is not None and item not in spec.choices:
            raise ParameterError(f"{where}: item {shown(item)} refused; accepted values are {', '.join(spec.choices)}")
    if len(set(items)) != len(items):
        twice = next(item for item in items if items.count(item) > 1)
        raise ParameterError(f"{where} = {shown(value)}: {shown(twice)} is listed more than once")
    if (spec.lo is not None and len(items) < spec.lo) or (spec.hi is not None and len(items) > spec.hi):
        raise ParameterError(f"{where} = {shown(list(items))}: {len(items)} item(s); expected {spec.range_text()}")
    return items


def _check_range(where: str, spec: FieldSpec, arr: np.ndarray | float, shown: Any) -> None:
    if not isinstance(arr, np.ndarray):  # one number: no array round trip (a run builds a dozen parameter sets)
        if (spec.lo is not None and arr < spec.lo) or (spec.hi is not None and arr > spec.hi):
            raise ParameterError(f"{where} = {shown!r} is outside its range {spec.range_text()}")
        return
    bad = np.zeros(arr.shape, dtype=bool)
    if spec.lo is not None:
        bad |= arr < spec.lo
    if spec.hi is not None:
        bad |= arr > spec.hi
    if np.any(bad):
        first = float(arr[bad].flat[0]) if arr.ndim else shown
        raise ParameterError(f"{where} = {first!r} is outside its range {spec.range_text()}")


def replace(obj: T, **changes: Any) -> T:
    """A validated copy with some fields changed; unknown names are refused."""
    known = {f.name for f in dataclasses.fields(obj)}
    unknown = sorted(set(changes) - known)
    if unknown:
        raise ParameterError(
            f"{type(obj).__name__}: unknown parameter(s) {', '.join(unknown)}; accepted: {', '.join(sorted(known))}"
        )
    return dataclasses.replace(obj, **changes)


def from_mapping(cls: type[T], values: Mapping[str, Any], base: T | None = None) -> T:
    """Build a parameter set from name/value pairs (strings are parsed by type)."""
    start = base if base is not None else cls()
    specs = {s.name: s for s in fields_of(cls)}
    parsed: dict[str, Any] = {}
    for name, raw in values.items():
        if name not in specs:
            raise ParameterError(
                f"{cls.__name__}: unknown parameter {name!r}; accepted: {', '.join(sorted(specs))}"
            )
        parsed[name] = parse_value(specs[name], raw) if isinstance(raw, str) else raw
    return replace(start, **parsed)


def _parse_list(text: str) -> list[Any]:
    """A list as ROS's ``-p name:=[a, b]`` reads it (YAML flow syntax)."""
    import yaml

    try:
        value = yaml.safe_load(text) if text.strip() else []
    except yaml.YAMLError:
        raise ValueError(text) from None
    if not isinstance(value, list):
        raise ValueError(text)
    return value


def parse_value(spec: FieldSpec, text: str) -> Any:
    """Parse a command-line string into the field's type."""
    try:
        if spec.kind is bool:
            low = text.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if spec.kind is int:
            return int(text)
        if spec.kind is str:
            return text
        if spec.kind is tuple:
            return _parse_list(text)
        return float(text)
    except ValueError:
        raise ParameterError(
            f"{spec.name} = {shown(text)}: cannot be read as {spec.kind_text()}; range {spec.range_text()}"
        ) from None
