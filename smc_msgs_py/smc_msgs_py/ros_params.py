"""ROS parameters generated from the project's one schema (:mod:`smc_msgs_py.schema`).

Every ROS parameter of the nodes is described by a :class:`~smc_msgs_py.schema.FieldSpec`: either a field of a
parameter set (``fields_of(cls)``, optionally under a ``prefix.``) or a node-level setting built with
:func:`node_spec`. From a spec come the ROS type, the descriptor (description with the unit and range,
``FloatingPointRange``/``IntegerRange``, accepted choices in ``additional_constraints``, read-only flag), the
value check the nodes run in their on-set callbacks, and the text form ``smc run`` passes on a command line.

Choices made here: an open end of a range is given to ROS as +-DBL_MAX (or the int64 limits), so that
``ros2 param describe`` always shows a range; string choices cannot be expressed as a ROS range and are checked
by the node (and listed in ``additional_constraints``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult

from smc_msgs_py.schema import FieldSpec, ParameterError, ParamSet, _check_field, fields_of, parse_value, shown

__all__ = [
    "check_value",
    "declare_specs",
    "descriptor",
    "format_value",
    "locked",
    "node_spec",
    "own_changes",
    "parse_text",
    "ros_type",
    "ros_value",
    "schema_specs",
    "validation_result",
    "with_changes",
]

_INT64 = (-(2**63), 2**63 - 1)
_ROS_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
}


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


def ros_type(spec: FieldSpec) -> int:
    """The ``rcl_interfaces/ParameterType`` of a spec's kind."""
    if spec.kind not in _ROS_TYPES:
        raise TypeError(f"parameter {spec.name}: kind {spec.kind!r} has no ROS parameter type")
    return int(_ROS_TYPES[spec.kind])


def ros_value(spec: FieldSpec, value: Any) -> Any:
    """``value`` as the Python type ROS stores for the spec (float for doubles, even if given an int)."""
    if spec.kind is float:
        return float(value)
    if spec.kind is int:
        return int(value)
    if spec.kind is bool:
        return bool(value)
    return str(value)


def descriptor(spec: FieldSpec, name: str | None = None) -> ParameterDescriptor:
    """The ROS descriptor of a spec: typed, described (with unit and range), ranged, read-only as declared."""
    desc = ParameterDescriptor()
    desc.name = name if name is not None else spec.name
    desc.type = ros_type(spec)
    desc.description = spec.description()
    desc.read_only = bool(spec.read_only)
    if spec.choices is not None:
        desc.additional_constraints = "one of: " + ", ".join(spec.choices)
    if spec.kind is float and (spec.lo is not None or spec.hi is not None):
        lo = -sys.float_info.max if spec.lo is None else float(spec.lo)
        hi = sys.float_info.max if spec.hi is None else float(spec.hi)
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    elif spec.kind is int and (spec.lo is not None or spec.hi is not None):
        lo_i = _INT64[0] if spec.lo is None else math.ceil(spec.lo)
        hi_i = _INT64[1] if spec.hi is None else math.floor(spec.hi)
        desc.integer_range = [IntegerRange(from_value=int(lo_i), to_value=int(hi_i), step=1)]
    return desc


def check_value(spec: FieldSpec, value: Any, where: str | None = None) -> Any:
    """The checked value (type, range, choices) or :class:`ParameterError` naming the parameter as ``where``
    (e.g. ``controller.super_twisting.k1``; default: the spec's name)."""
    if spec.kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    owner, _, name = (where or spec.name).rpartition(".")
    named = dataclasses.replace(spec, name=name) if name != spec.name else spec
    return _check_field(owner or "parameter", named, value)


def with_changes(node_name: str, specs: Mapping[str, FieldSpec], values: Mapping[str, Any],
                 params: Any) -> dict[str, Any]:
    """A copy of ``values`` with each of ``params`` (rclpy Parameters) applied, every one checked with
    :func:`check_value` as ``<node_name>.<name>``; :class:`ParameterError` for an undeclared name."""
    out = dict(values)
    for p in params:
        spec = specs.get(p.name)
        if spec is None:
            raise ParameterError(f"{node_name}: unknown parameter {shown(p.name)}")
        out[p.name] = check_value(spec, p.value, f"{node_name}.{p.name}")
    return out


def own_changes(specs: Mapping[str, FieldSpec], values: Mapping[str, Any], params: Any) -> list[Any]:
    """The parameters of ``params`` that are the node's own (in ``specs``) and change a value.

    What the nodes' callbacks act on. The others pass untouched: rclpy's own parameters (``use_sim_time``,
    ``start_type_description_service``; rclpy applies them itself) and values equal to the ones in force, so that
    ``ros2 param load`` of a node's own ``ros2 param dump`` changes nothing and is refused nothing."""
    out = []
    for p in params:
        if p.name in specs and (p.name not in values or values[p.name] != p.value
                                or type(values[p.name]) is not type(p.value)):
            out.append(p)
    return out


def validation_result(check: Callable[[Any], Any], params: Any) -> SetParametersResult:
    """The on-set callback's answer: ``check(params)`` raising :class:`ParameterError` refuses the whole
    change with its message as the reason (the node keeps every old value); anything else accepts it."""
    try:
        check(params)
    except ParameterError as err:
        return SetParametersResult(successful=False, reason=str(err)[:MAX_REASON_CHARS])
    return SetParametersResult(successful=True)


MAX_REASON_CHARS = 400
"""Longest refusal reason sent back (the messages are short already; this bounds any that is not)."""

LOCK_SAFETY = node_spec("lock_safety", False, read_only=True,
                        doc="make the node's safety parameters read-only for this experiment (set at start-up)")
"""The start-up switch that locks a node's safety parameters (:func:`locked`)."""


def locked(specs: Mapping[str, FieldSpec], names: Iterable[str]) -> dict[str, FieldSpec]:
    """``specs`` with ``names`` made read-only: ROS then refuses every run-time change of them (``ros2 param
    describe`` shows it), while start-up values still set them."""
    lock = set(names)
    return {k: dataclasses.replace(v, read_only=True) if k in lock else v for k, v in specs.items()}


def declare_specs(node: Any, specs: Mapping[str, FieldSpec]) -> dict[str, Any]:
    """Declare every spec on ``node`` (typed default and descriptor); returns the values in force.

    Values given at start-up (``--ros-args -p`` or a parameters file) override the defaults; they are checked
    against the spec and a bad one raises :class:`ParameterError` naming it.
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

    values: dict[str, Any] = {}
    for name, spec in specs.items():
        try:
            p = node.declare_parameter(name, ros_value(spec, spec.default), descriptor(spec, name))
        except (InvalidParameterTypeException, InvalidParameterValueException) as err:
            raise ParameterError(f"{node.get_name()}.{name}: {err}; expected {spec.kind.__name__} "
                                 f"in {spec.range_text()}") from None
        values[name] = check_value(spec, p.value, f"{node.get_name()}.{name}")
    return values


def parse_text(spec: FieldSpec, text: str, where: str | None = None) -> Any:
    """A command-line string as the spec's type, checked (:class:`ParameterError` naming ``where``)."""
    label = where or spec.name
    return check_value(spec, parse_value(dataclasses.replace(spec, name=label), text), label)


def format_value(spec: FieldSpec, value: Any) -> str:
    """The text ROS's ``-p name:=value`` parser reads back as the spec's type (doubles always look like doubles,
    strings are quoted when YAML would read them as something else)."""
    if spec.kind is bool:
        return "true" if value else "false"
    if spec.kind is int:
        return str(int(value))
    if spec.kind is float:
        text = repr(float(value))
        return text if any(c in text for c in ".eEn") else text + ".0"
    text = str(value)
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
