"""ROS parameters served from the project's one schema: descriptors, declaration and the parameter host.

Every ROS parameter of the nodes is a :class:`~smc_msgs_py.schema.FieldSpec` (:mod:`smc_msgs_py.param_specs`).
From a spec come the ROS type and the descriptor (description with the unit and range,
``FloatingPointRange``/``IntegerRange``, accepted choices in ``additional_constraints``, read-only flag);
:class:`ParameterHost` declares a node's specs and runs every change through the node's one build and apply.

Choices made here: an open end of a range is given to ROS as +-DBL_MAX (or the int64 limits), so that
``ros2 param describe`` always shows a range; string choices cannot be expressed as a ROS range and are checked
by the node (and listed in ``additional_constraints``); a list of strings (kind ``tuple``) is a string array,
its number of items in the description and checked by the node.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, SetParametersResult

from smc_msgs_py.param_specs import changed_values, check_value
from smc_msgs_py.schema import FieldSpec, ParameterError

__all__ = ["CLOCK_FIXED_REASON", "MAX_REASON_CHARS", "USE_SIM_TIME", "ParameterHost", "declare_specs", "descriptor",
           "own_changes", "ros_type", "ros_value", "validation_result"]

_INT64 = (-(2**63), 2**63 - 1)
_ROS_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    tuple: ParameterType.PARAMETER_STRING_ARRAY,
}


def ros_type(spec: FieldSpec) -> int:
    """The ``rcl_interfaces/ParameterType`` of a spec's kind."""
    if spec.kind not in _ROS_TYPES:
        raise TypeError(f"parameter {spec.name}: kind {spec.kind!r} has no ROS parameter type")
    return int(_ROS_TYPES[spec.kind])


def ros_value(spec: FieldSpec, value: Any) -> Any:
    """``value`` as the Python type ROS stores for the spec (float for doubles, even if given an int; a list of
    strings for a string array)."""
    if spec.kind is float:
        return float(value)
    if spec.kind is int:
        return int(value)
    if spec.kind is bool:
        return bool(value)
    if spec.kind is tuple:
        return [str(v) for v in value]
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


def own_changes(specs: Mapping[str, FieldSpec], values: Mapping[str, Any], params: Any) -> list[Any]:
    """The parameters of ``params`` that are the node's own (in ``specs``) and change a value.

    What the nodes' callbacks act on. The others pass untouched: rclpy's own parameters (``use_sim_time``,
    ``start_type_description_service``; rclpy applies them itself) and values equal to the ones in force, so that
    ``ros2 param load`` of a node's own ``ros2 param dump`` changes nothing and is refused nothing."""
    return [p for p in params if p.name in specs and (p.name not in values or _differs(values[p.name], p.value))]


def _differs(old: Any, new: Any) -> bool:
    """Whether ``new`` (as rclpy gives it) changes ``old`` (as the node keeps it): a list parameter is kept as a
    tuple and comes as a list; other values differ in value or type (``1`` is not ``1.0``)."""
    if isinstance(old, tuple):
        return not isinstance(new, (list, tuple)) or old != tuple(new)
    return bool(old != new) or type(old) is not type(new)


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
            raise ParameterError(f"{node.get_name()}.{name}: {err}; expected {spec.kind_text()} "
                                 f"in {spec.range_text()}") from None
        values[name] = check_value(spec, p.value, f"{node.get_name()}.{name}")
    return values




Build = Callable[[dict[str, Any], tuple[str, ...]], Any]
"""``build(values, changed)``: what a change makes (a law, a trajectory, ...) from all the node's values after it
and the names it changes; pure (the node is untouched), raising :class:`ParameterError` to refuse it."""

Apply = Callable[[Any, dict[str, Any], tuple[str, ...]], None]
"""``apply(built, values, changed)``: puts an accepted change in force."""


USE_SIM_TIME = "use_sim_time"

CLOCK_FIXED_REASON = (f"{USE_SIM_TIME} is fixed while the node runs (its loop, stamps and periods keep the clock they "
                      f"started on); start it with -p {USE_SIM_TIME}:=true or false instead")
"""Why a node with a fixed clock refuses a change of ``use_sim_time`` (after its name)."""


def _changes_clock(node: Any, params: Sequence[Any]) -> bool:
    """Whether ``params`` set ``use_sim_time`` to a boolean other than the node's (rclpy refuses a non-boolean)."""
    return any(p.name == USE_SIM_TIME and isinstance(p.value, bool)
               and p.value != node.get_parameter(USE_SIM_TIME).value for p in params)


class ParameterHost:
    """A node's parameters: declared from their specs, and every change run through one build and one apply.

    ``ros2 param set`` (and ``set_parameters`` of any client) reaches the node's on-set callback, which checks the
    changed values against their specs (:func:`smc_msgs_py.param_specs.changed_values`) and calls ``build`` with
    all the values after the change: anything raised as :class:`ParameterError` refuses the whole request with
    that reason, and every old value stays. The post-set callback then calls ``apply`` with what ``build`` made
    for that very request (it is built once). Values equal to the ones in force and rclpy's own parameters
    (``use_sim_time``) pass untouched (:func:`own_changes`).

    ``values`` are parameters declared already (read first because they decide the others' specs); the rest of
    ``specs`` is declared here. :attr:`values` holds every value in force.

    ``fixed_clock``: ``use_sim_time`` keeps its start-up value; a change is refused with
    :data:`CLOCK_FIXED_REASON` (set it before the host is made, or with ``-p use_sim_time:=true``). For a node
    whose loop, stamps and periods run on its clock: rclpy would switch the clock at once, to 0 until a /clock
    message comes and then to another time base, while the node's timers and the times it holds stay on the old
    one (the plant kept ticking on the wall clock and stamped 0).
    """

    def __init__(self, node: Any, specs: Mapping[str, FieldSpec], build: Build, apply: Apply,
                 values: Mapping[str, Any] | None = None, *, fixed_clock: bool = False) -> None:
        self.node = node
        self.fixed_clock = fixed_clock
        self.specs = dict(specs)
        self.values: dict[str, Any] = dict(values or {})
        self.values.update(declare_specs(node, {k: v for k, v in self.specs.items() if k not in self.values}))
        self._build = build
        self._apply = apply
        self._kept: tuple[tuple[tuple[str, str], ...], dict[str, Any], tuple[str, ...], Any] | None = None
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._post_set)

    def candidate(self, changes: Mapping[str, Any]) -> tuple[dict[str, Any], tuple[str, ...], Any]:
        """(all values after ``changes``, the changed names, what ``build`` makes of them); ParameterError if
        refused. Nothing is applied."""
        values = changed_values(self.node.get_name(), self.specs, self.values, changes)
        names = tuple(changes)
        return values, names, self._build(values, names)

    def _on_set(self, params: list[Any]) -> SetParametersResult:
        self._kept = None
        if self.fixed_clock and _changes_clock(self.node, params):
            return SetParametersResult(successful=False, reason=f"{self.node.get_name()}.{CLOCK_FIXED_REASON}")
        changes = own_changes(self.specs, self.values, params)

        def check(ps: list[Any]) -> None:
            if ps:
                self._kept = (_change_key(ps), *self.candidate({p.name: p.value for p in ps}))

        return validation_result(check, changes)

    def _post_set(self, params: list[Any]) -> None:
        changes = own_changes(self.specs, self.values, params)
        if not changes:
            return
        kept, self._kept = self._kept, None
        if kept is not None and kept[0] == _change_key(changes):
            values, names, built = kept[1:]
        else:  # a change the on-set callback did not see (rclpy calls both for every accepted request)
            values, names, built = self.candidate({p.name: p.value for p in changes})
        self.values = values
        self._apply(built, values, names)


def _change_key(params: Sequence[Any]) -> tuple[tuple[str, str], ...]:
    """What identifies a parameter change (the names and values of the request)."""
    return tuple((p.name, repr(p.value)) for p in params)
