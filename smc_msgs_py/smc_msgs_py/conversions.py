"""Messages <-> plain values: how the project's commands, joint states and records are filled and read.

Pure functions (no node, no clock). Readers are duck-typed: they take any object with the message's attributes,
so the same code decodes rclpy messages in a node and ``rosbags`` messages read from a bag (there ``data`` is a
numpy array). Writers build rclpy messages and import the message classes lazily. The reference preview is
:mod:`smc_msgs_py.preview`; the pre-serialized bytes the 1 kHz publishers send are :mod:`smc_msgs_py.wire`.

Times: ROS stamps are handled as integer nanoseconds (``*_ns``, exact); experiment times as float seconds.
Layouts are those of :mod:`smc_msgs_py.layouts`.
"""

from __future__ import annotations

import array
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from smc_msgs_py.errors import SmcError
from smc_msgs_py.layouts import (
    COMMAND_STAMP_DIGITS,
    COMMAND_STAMP_PREFIX,
    COMMAND_UNIT_LABELS,
    UNIT_LABEL_MODES,
    Field,
    RecordLayout,
)
from smc_msgs_py.schema import shown

__all__ = [
    "COMMAND_FAULTS",
    "JOINT_STATE_FAULTS",
    "NS_PER_S",
    "CommandError",
    "JointSelector",
    "JointStateError",
    "clamp_command",
    "command_dims",
    "command_stamp_label",
    "join_ns",
    "make_command_msg",
    "make_joint_state_msg",
    "make_record_msg",
    "pack_record",
    "parse_command",
    "parse_joint_state",
    "parse_stamped_command",
    "read_joint_state",
    "read_record",
    "record_layout_of",
    "set_float_data",
    "set_joint_state",
    "set_layout",
    "split_ns",
    "stamp_ns",
]

NS_PER_S = 1_000_000_000


COMMAND_FAULTS: tuple[str, ...] = ("layout", "wrong_unit", "wrong_length", "non_finite", "beyond_limit")
"""Reasons a command is refused (``CommandError.reason``), and ``beyond_limit``: accepted but clamped."""

JOINT_STATE_FAULTS: tuple[str, ...] = ("wrong_names", "wrong_length", "non_finite")
"""Reasons :class:`JointSelector` refuses a ``/joint_states`` sample (``JointStateError.reason``)."""


class CommandError(SmcError, ValueError):
    """A command message that the plant refuses; the text says why, ``reason`` is one of :data:`COMMAND_FAULTS`."""

    def __init__(self, text: str, reason: str = "layout") -> None:
        super().__init__(text)
        self.reason = reason


class JointStateError(SmcError, ValueError):
    """A ``/joint_states`` sample a node refuses; ``reason`` is one of :data:`JOINT_STATE_FAULTS`."""

    def __init__(self, text: str, reason: str) -> None:
        super().__init__(text)
        self.reason = reason



# -- time -------------------------------------------------------------------------------------------------


def split_ns(t_ns: int) -> tuple[int, int]:
    """ROS time in ns -> (sec, nanosec) with 0 <= nanosec < 1e9."""
    sec, nanosec = divmod(int(t_ns), NS_PER_S)
    return sec, nanosec


def join_ns(sec: int | float, nanosec: int | float) -> int:
    """(sec, nanosec) -> ns (accepts floats holding integers, as a preview header does)."""
    return int(sec) * NS_PER_S + int(nanosec)


def stamp_ns(stamp: Any) -> int:
    """A ``builtin_interfaces/Time`` (``sec``, ``nanosec``) in ns."""
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


def set_float_data(msg: Any, values: Sequence[float]) -> None:
    """``msg.data = values`` as float64, the cheap way (an ``array('d')`` skips per-element checks)."""
    msg.data = array.array("d", values)



# -- commands ---------------------------------------------------------------------------------------------


def command_dims(input_mode: str, n_inputs: int, stamp_ns: int | None = None) -> list[tuple[str, int, int]]:
    """The dimensions of a command for a plant taking ``input_mode``: (unit label, M, M), and with ``stamp_ns``
    (the sample the command answers) a second one, (``stamp_ns=<19 digits>``, 1, 1) (:mod:`smc_msgs_py.layouts`)."""
    if input_mode not in COMMAND_UNIT_LABELS:
        raise ValueError(f"input mode {input_mode!r}: accepted {', '.join(COMMAND_UNIT_LABELS)}")
    dims = [(COMMAND_UNIT_LABELS[input_mode], int(n_inputs), int(n_inputs))]
    if stamp_ns is not None:
        dims.append((command_stamp_label(stamp_ns), 1, 1))
    return dims


def command_stamp_label(stamp_ns: int) -> str:
    """The label of a command's stamp dimension (ValueError for a stamp that does not fit its 19 digits)."""
    t = int(stamp_ns)
    if not 0 <= t < 10**COMMAND_STAMP_DIGITS:
        raise ValueError(f"command stamp {t} ns: accepted 0 to {10**COMMAND_STAMP_DIGITS - 1}")
    return f"{COMMAND_STAMP_PREFIX}{t:0{COMMAND_STAMP_DIGITS}d}"


def make_command_msg(input_mode: str, n_inputs: int, stamp_ns: int | None = None) -> Any:
    """An empty command message with its layout filled (fill ``data`` with :func:`set_float_data`); with
    ``stamp_ns``, stamped with the sample it answers."""
    from std_msgs.msg import Float64MultiArray

    msg = Float64MultiArray()
    set_layout(msg, command_dims(input_mode, n_inputs, stamp_ns), 0)
    set_float_data(msg, [0.0] * n_inputs)
    return msg



def parse_command(msg: Any, input_mode: str, n_inputs: int) -> tuple[float, ...]:
    """The command values if the message is a well-formed command in ``input_mode``'s unit (see
    :func:`parse_stamped_command`, which also gives the stamp of the sample it answers)."""
    return parse_stamped_command(msg, input_mode, n_inputs)[0]


def parse_stamped_command(msg: Any, input_mode: str, n_inputs: int) -> tuple[tuple[float, ...], int | None]:
    """(command values, stamp in ns of the sample it answers or None) if the message is a well-formed command in
    ``input_mode``'s unit.

    Two forms are accepted: the project's (a first layout dimension labelled with the unit, size = stride = the
    number of inputs, ``data_offset`` 0, and optionally a second dimension labelled
    :data:`~smc_msgs_py.layouts.COMMAND_STAMP_PREFIX` + the sample's stamp in ns, size = stride = 1), and a plain
    array without a layout, as ``ros2 topic pub``, rqt or a ros2_control forward command controller sends it: then
    the values are one per input, in the plant's ``input_mode`` unit, and there is no stamp. Raises
    :class:`CommandError` naming what is wrong: more dimensions, a unit label that is not the plant's, a size,
    stride or offset that does not describe exactly the inputs, a stamp dimension that is not one, more or fewer
    values than inputs (checked before any value is read: a huge array costs nothing more), non-finite values.
    """
    expected = COMMAND_UNIT_LABELS.get(input_mode)
    layout = msg.layout
    dims = layout.dim
    values = msg.data
    n = len(values)
    if n != n_inputs:
        what = "more" if n > n_inputs else "fewer"
        raise CommandError(f"command has {n} values ({what} than inputs); this plant has {n_inputs} input(s)",
                           "wrong_length")
    if int(layout.data_offset) != 0:
        raise CommandError(f"command data_offset {int(layout.data_offset)} refused: the values start at 0", "layout")
    if len(dims) > 2:
        raise CommandError(f"command has {len(dims)} layout dimensions; expected none, 1 labelled {expected!r}, or "
                           f"that and a {COMMAND_STAMP_PREFIX!r} one", "layout")
    stamp: int | None = None
    if dims:
        label = dims[0].label
        if label != expected:
            known = UNIT_LABEL_MODES.get(label)
            what = f"a {known} command" if known else f"unit label {label[:60]!r}"
            raise CommandError(f"{what} refused: this plant takes {input_mode} ({expected!r})", "wrong_unit")
        size, stride = int(dims[0].size), int(dims[0].stride)
        if size != n_inputs or stride != n_inputs:
            raise CommandError(f"command layout size {size}, stride {stride}; this plant has {n_inputs} input(s) "
                               "(size = stride = inputs)", "wrong_length" if size != n_inputs else "layout")
    if len(dims) == 2:
        label, size, stride = dims[1].label, int(dims[1].size), int(dims[1].stride)
        digits = label[len(COMMAND_STAMP_PREFIX):] if label.startswith(COMMAND_STAMP_PREFIX) else ""
        if not (len(digits) == COMMAND_STAMP_DIGITS and digits.isdigit() and digits.isascii()) or size != 1 \
                or stride != 1:
            raise CommandError(f"command's second dimension ({label[:60]!r}, size {size}, stride {stride}) is not a "
                               f"stamp ({COMMAND_STAMP_PREFIX}<{COMMAND_STAMP_DIGITS} digits>, size 1, stride 1)",
                               "layout")
        stamp = int(digits)
    out = tuple(float(v) for v in values)
    for v in out:
        if not math.isfinite(v):
            raise CommandError(f"command value {v!r} is not finite", "non_finite")
    return out, stamp


def clamp_command(values: Sequence[float], lo: float, hi: float) -> tuple[tuple[float, ...], bool]:
    """(values clamped to [lo, hi], whether any was outside): a command beyond the supply limit is clamped, not
    refused (the plant's own step clamps it the same way; the node counts it as ``beyond_limit``)."""
    clamped = False
    out = []
    for v in values:
        if v < lo:
            out.append(lo)
            clamped = True
        elif v > hi:
            out.append(hi)
            clamped = True
        else:
            out.append(v)
    return tuple(out), clamped


# -- joint states -----------------------------------------------------------------------------------------


def make_joint_state_msg(names: Sequence[str]) -> Any:
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.name = list(names)
    return msg


def set_joint_state(msg: Any, t_ns: int, position: Sequence[float], velocity: Sequence[float],
                    effort: Sequence[float]) -> None:
    """Fill stamp (ns, ROS time) and the three per-joint arrays (rad, rad/s, N m)."""
    msg.header.stamp.sec, msg.header.stamp.nanosec = split_ns(t_ns)
    msg.position = array.array("d", position)
    msg.velocity = array.array("d", velocity)
    msg.effort = array.array("d", effort)




class JointSelector:
    """The positions of ``joint_names``, picked by name from any ``/joint_states`` sample, as a ros2_control
    controller reads its ``joints``: the sample may carry any number of other joints, in any order (a
    joint_state_broadcaster's). Where each joint sits is found once per list of names and kept (a publisher sends
    the same list every time); a sample with exactly ``joint_names``, the project's plant's, is read as it is.

    :meth:`parse` refuses (:class:`JointStateError` with its reason): a sample lacking one of ``joint_names`` or
    naming it more than once (``wrong_names``), a position array of another length than the names or
    velocity/effort arrays neither empty nor of that length (``wrong_length``), a non-finite position of a selected
    joint (``non_finite``; the other joints' values, velocity and effort are not used and not checked for
    finiteness). Stamps are checked by the caller, which knows its clock.
    """

    def __init__(self, joint_names: Sequence[str]) -> None:
        self.joint_names = tuple(joint_names)
        self._names = self.joint_names
        self._index: tuple[int, ...] | None = None
        """Where each joint sits in a sample named ``_names``; None: in order, nothing else (``_names`` is ours)."""

    def _locate(self, names: tuple[str, ...]) -> tuple[int, ...] | None:
        if names == self.joint_names:
            return None
        index = []
        for joint in self.joint_names:
            count = names.count(joint)
            if count != 1:
                what = "lacks" if count == 0 else f"names {count} times"
                raise JointStateError(f"joint names {shown(list(names))} {what} {joint!r}; expected "
                                      f"{list(self.joint_names)!r} among them", "wrong_names")
            index.append(names.index(joint))
        return tuple(index)

    def parse(self, msg: Any) -> tuple[int, tuple[float, ...]]:
        """(stamp_ns, positions of ``joint_names`` in their order) of a sample; see the class docstring."""
        names = tuple(msg.name)
        if names != self._names:
            self._index = self._locate(names)
            self._names = names
        n = len(names)
        values = msg.position
        if len(values) != n:
            raise JointStateError(f"{len(values)} positions for {n} joint(s)", "wrong_length")
        for field_name in ("velocity", "effort"):
            m = len(getattr(msg, field_name))
            if m not in (0, n):
                raise JointStateError(f"{m} {field_name} values for {n} joint(s)", "wrong_length")
        index = self._index
        position = tuple(map(float, values)) if index is None else tuple(float(values[i]) for i in index)
        for v in position:
            if not math.isfinite(v):
                raise JointStateError(f"position {v!r} is not finite", "non_finite")
        return stamp_ns(msg.header.stamp), position


def parse_joint_state(msg: Any, joint_names: Sequence[str]) -> tuple[int, tuple[float, ...]]:
    """(stamp_ns, positions of ``joint_names``) of one ``/joint_states`` sample (:class:`JointSelector`, which a
    node keeps for every sample)."""
    return JointSelector(joint_names).parse(msg)


def read_joint_state(msg: Any) -> tuple[int, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(stamp_ns, position, velocity, effort) of a JointState; empty fields give empty tuples."""
    return (stamp_ns(msg.header.stamp), tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


# -- records ----------------------------------------------------------------------------------------------


def set_layout(msg: Any, dims: Sequence[tuple[str, int, int]], data_offset: int) -> None:
    """``msg.layout``: one ``MultiArrayDimension`` per (label, size, stride), and ``data_offset``."""
    from std_msgs.msg import MultiArrayDimension

    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
    msg.layout.data_offset = data_offset


def make_record_msg(layout: RecordLayout) -> Any:
    """A Float64MultiArray whose layout names the record's fields (reuse it; refill ``data`` each time)."""
    from std_msgs.msg import Float64MultiArray

    msg = Float64MultiArray()
    set_layout(msg, layout.dims(), 0)
    set_float_data(msg, [math.nan] * layout.size)
    return msg


def pack_record(layout: RecordLayout, values: Mapping[str, Any]) -> list[float]:
    """The flat data of a record; a field not given is NaN, a scalar fills a field of size 1."""
    data = [math.nan] * layout.size
    offsets, sizes = layout.offsets, layout.sizes
    for name, value in values.items():
        start = offsets.get(name)
        if start is None:
            raise KeyError(f"record has no field {name!r}; fields: {', '.join(layout.names())}")
        size = sizes[name]
        if isinstance(value, (int, float, np.floating, np.integer)):
            if size != 1:
                raise ValueError(f"record field {name} takes {size} values, got one")
            data[start] = float(value)
            continue
        comps = tuple(value)
        if len(comps) != size:
            raise ValueError(f"record field {name} takes {size} value(s), got {len(comps)}")
        data[start : start + size] = [float(c) for c in comps]
    return data


def record_layout_of(msg: Any) -> RecordLayout:
    """The record layout a message carries (checks that offsets are the running sum of sizes)."""
    fields = []
    offset = 0
    for d in msg.layout.dim:
        if int(d.stride) != offset:
            raise ValueError(f"record field {d.label!r}: stride {d.stride} is not its offset {offset}")
        fields.append(Field(str(d.label), int(d.size)))
        offset += int(d.size)
    if offset != len(msg.data):
        raise ValueError(f"record layout covers {offset} values, message has {len(msg.data)}")
    return RecordLayout(fields)


def read_record(msg: Any) -> dict[str, np.ndarray]:
    """Every field of a record message as a float64 array (shape (size,))."""
    layout = record_layout_of(msg)
    data = np.asarray(msg.data, dtype=float)
    return {f.name: data[layout.slice(f.name)] for f in layout.fields}
