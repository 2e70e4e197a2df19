"""Parameter specs shared by the nodes and the commands, without ROS.

Every parameter of the nodes is a :class:`~smc_msgs_py.schema.FieldSpec`: a field of a parameter set
(:func:`schema_specs`, optionally under a ``prefix.``) or a node-level setting (:func:`node_spec`). This module
checks values against specs (:func:`check_value`, :func:`changed_values`) and converts them to and from the
text a command line or ``-p name:=value`` carries; :mod:`smc_msgs_py.ros_params` turns the same specs into ROS
descriptors and serves them on a node.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping
from typing import Any

from smc_msgs_py.schema import FieldSpec, ParameterError, ParamSet, _check_field, fields_of, parse_value, shown

__all__ = ["LOCK_SAFETY", "changed_values", "check_value", "format_value", "locked", "node_spec", "parse_text",
           "schema_specs"]


def node_spec(name: str, default: Any, *, kind: type | None = None, lo: float | None = None,
              hi: float | None = None, unit: str = "", doc: str = "", choices: Iterable[str] | None = None,
              read_only: bool = False) -> FieldSpec:
    """A node-level parameter described like a schema field."""
    return FieldSpec(
        name=name,
        kind=kind if kind is not None else type(default),
        default=default,
        lo=lo,
        hi=hi,
        unit=unit,
        doc=doc,
        choices=tuple(choices) if choices is not None else None,
        read_only=read_only,
    )


def schema_specs(cls: type[ParamSet], *, prefix: str = "", base: ParamSet | None = None,
                 read_only: bool | Iterable[str] = False) -> dict[str, FieldSpec]:
    """The specs of a parameter set's fields, keyed by ROS name (``prefix.field``).

    ``base`` gives the defaults (a shipped parameter set, say); ``read_only`` is a flag for all fields or the
    names of the fields that are read-only (a field the schema marks read-only always is).
    """
    ro_all = read_only is True
    ro_names = set() if isinstance(read_only, bool) else set(read_only)
    out: dict[str, FieldSpec] = {}
    for spec in fields_of(cls):
        default = getattr(base, spec.name) if base is not None else spec.default
        name = f"{prefix}.{spec.name}" if prefix else spec.name
        ro = spec.read_only or ro_all or spec.name in ro_names
        out[name] = FieldSpec(spec.name, spec.kind, default, spec.lo, spec.hi, spec.unit, spec.doc, spec.choices, ro)
    return out


def check_value(spec: FieldSpec, value: Any, where: str | None = None) -> Any:
    """The checked value (type, range, choices) or :class:`ParameterError` naming the parameter as ``where``
    (e.g. ``controller.super_twisting.k1``; default: the spec's name)."""
    if spec.kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    owner, _, name = (where or spec.name).rpartition(".")
    named = dataclasses.replace(spec, name=name) if name != spec.name else spec
    return _check_field(owner or "parameter", named, value)


def changed_values(owner: str, specs: Mapping[str, FieldSpec], values: Mapping[str, Any],
                   changes: Mapping[str, Any]) -> dict[str, Any]:
    """A copy of ``values`` with ``changes`` applied, each checked with :func:`check_value` as
    ``<owner>.<name>``; :class:`ParameterError` for a name not in ``specs``."""
    out = dict(values)
    for name, value in changes.items():
        spec = specs.get(name)
        if spec is None:
            raise ParameterError(f"{owner}: unknown parameter {shown(name)}")
        out[name] = check_value(spec, value, f"{owner}.{name}")
    return out


LOCK_SAFETY = node_spec("lock_safety", False, read_only=True,
                        doc="make the node's safety parameters read-only for this experiment (set at start-up)")
"""The start-up switch that locks a node's safety parameters (:func:`locked`)."""


def locked(specs: Mapping[str, FieldSpec], names: Iterable[str]) -> dict[str, FieldSpec]:
    """``specs`` with ``names`` made read-only: ROS then refuses every run-time change of them (``ros2 param
    describe`` shows it), while start-up values still set them."""
    lock = set(names)
    return {k: dataclasses.replace(v, read_only=True) if k in lock else v for k, v in specs.items()}


def parse_text(spec: FieldSpec, text: str, where: str | None = None) -> Any:
    """A command-line string as the spec's type, checked (:class:`ParameterError` naming ``where``)."""
    label = where or spec.name
    return check_value(spec, parse_value(dataclasses.replace(spec, name=label), text), label)


def format_value(spec: FieldSpec, value: Any) -> str:
    """The text ROS's ``-p name:=value`` parser reads back as the spec's type (doubles always look like doubles,
    strings are quoted when YAML would read them as something else, a list is ``[a, b]``)."""
    if spec.kind is bool:
        return "true" if value else "false"
    if spec.kind is int:
        return str(int(value))
    if spec.kind is float:
        text = repr(float(value))
        return text if any(c in text for c in ".eEn") else text + ".0"
    if spec.kind is tuple:
        return "[" + ", ".join(_string_text(str(v)) for v in value) + "]"
    return _string_text(str(value))


def _string_text(text: str) -> str:
    """A string as YAML reads it back as that string (quoted unless plain)."""
    plain = text and all(c.isalnum() or c in "_-/." for c in text) and not _yaml_special(text)
    return text if plain else "'" + text.replace("'", "''") + "'"


def _yaml_special(text: str) -> bool:
    low = text.lower()
    if low in ("true", "false", "yes", "no", "on", "off", "null", "~", ""):
        return True
    try:
        float(text)
    except ValueError:
        return False
    return True
