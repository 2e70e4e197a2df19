"""Messages <-> plain values: the only place that knows how the project's messages are filled.

Pure functions (no node, no clock). Readers are duck-typed: they take any object with the message's attributes,
so the same code decodes rclpy messages in a node and ``rosbags`` messages read from a bag (there ``data`` is a
numpy array). Writers build rclpy messages and import the message classes lazily.

Times: ROS stamps are handled as integer nanoseconds (``*_ns``, exact); experiment times as float seconds.
Layouts are those of :mod:`smc_msgs_py.layouts`.

Modelling choice for the reference between preview samples: the value at time t is the Taylor expansion from the
last sample at or before t, using the derivatives the sample carries (exact for trajectories that are cubic
between samples; a step of the reference is seen at the first sample at or after it, i.e. quantized to the
preview's sample period). Outside the preview the first or last sample is held with zero derivatives and the
result is flagged stale.
"""

from __future__ import annotations

import array
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from smc_msgs_py.errors import SmcError
from smc_msgs_py.layouts import (
    COMMAND_STAMP_DIGITS,
    COMMAND_STAMP_PREFIX,
    COMMAND_UNIT_LABELS,
    PREVIEW_DIM_LABELS,
    PREVIEW_HEADER_SIZE,
    UNIT_LABEL_MODES,
    Field,
    RecordLayout,
)

__all__ = [
    "COMMAND_FAULTS",
    "JOINT_STATE_FAULTS",
    "NS_PER_S",
    "CommandError",
    "CommandWire",
    "FixedArrayWire",
    "JointStateError",
    "JointStateWire",
    "Preview",
    "PreviewError",
    "clamp_command",
    "command_dims",
    "command_stamp_label",
    "join_ns",
    "make_command_msg",
    "make_joint_state_msg",
    "make_preview_msg",
    "make_record_msg",
    "pack_record",
    "parse_command",
    "parse_joint_state",
    "parse_stamped_command",
    "preview_data",
    "read_joint_state",
    "read_preview",
    "read_record",
    "record_layout_of",
    "set_float_data",
    "set_joint_state",
    "split_ns",
    "stamp_ns",
]

NS_PER_S = 1_000_000_000
_EPS = 1.0e-9


COMMAND_FAULTS: tuple[str, ...] = ("layout", "wrong_unit", "wrong_length", "non_finite", "beyond_limit")
"""Reasons a command is refused (``CommandError.reason``), and ``beyond_limit``: accepted but clamped."""

JOINT_STATE_FAULTS: tuple[str, ...] = ("wrong_names", "wrong_length", "non_finite")
"""Reasons :func:`parse_joint_state` refuses a ``/joint_states`` sample (``JointStateError.reason``)."""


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


class PreviewError(SmcError, ValueError):
    """A reference preview message whose layout does not match :mod:`smc_msgs_py.layouts`."""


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


class FixedArrayWire:
    """The CDR bytes of a ``Float64MultiArray`` whose layout and length do not change, built without rclpy.

    At 1 kHz converting a message object to its wire form costs more than the work it carries (measured 21 us for
    the 17-dimension controller record: rclpy walks every ``MultiArrayDimension`` of the layout each time,
    docs/timing.md). The layout's bytes are the same in every message, and ``data`` (a ``sequence<float64>``, the
    message's last member) is its last ``8 n`` bytes: so the message is serialized ONCE here, and
    :meth:`payload` appends the packed values to that constant prefix. ``Publisher.publish`` sends ``bytes`` as
    the serialized message unchanged (``publish_raw``): subscribers, bags and readers see exactly what
    publishing the message would give (same layout, same values, same bytes).

    The construction checks that claim on this machine (the bytes of a probe message must equal prefix + packed
    probe: CDR little-endian on a little-endian host); if it does not hold, :meth:`payload` fills and returns the
    message itself instead (``raw`` is False), which publishes the same thing the slow way. ``msg`` is used as
    the template (its ``data`` is overwritten) and must keep its layout while this object is in use.
    """

    def __init__(self, msg: Any, n_values: int) -> None:
        from rclpy.serialization import serialize_message

        self.msg = msg
        self.n_values = int(n_values)
        probe = array.array("d", [0.5 + i for i in range(self.n_values)])
        msg.data = probe
        wire = serialize_message(msg)
        cut = len(wire) - 8 * self.n_values
        self.prefix = wire[:cut]
        self.raw = cut > 0 and wire[cut:] == probe.tobytes()
        set_float_data(msg, [math.nan] * self.n_values)

    def payload(self, values: Sequence[float]) -> Any:
        """What to publish for ``values`` (exactly ``n_values`` floats): the wire bytes, or the filled message.

        ValueError if the number of values is not ``n_values`` (a wrong count would change the layout)."""
        data = array.array("d", values)
        if len(data) != self.n_values:
            raise ValueError(f"{len(data)} values for a message of {self.n_values}")
        if self.raw:
            return self.prefix + data.tobytes()
        self.msg.data = data
        return self.msg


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
    _set_dims(msg, command_dims(input_mode, n_inputs, stamp_ns), 0)
    set_float_data(msg, [0.0] * n_inputs)
    return msg


def _same_array_msg(a: Any, b: Any) -> bool:
    """Two Float64MultiArray messages with the same layout and data."""
    dims = [(d.label, d.size, d.stride) for d in a.layout.dim] == [(d.label, d.size, d.stride) for d in b.layout.dim]
    return dims and a.layout.data_offset == b.layout.data_offset and list(a.data) == list(b.data)


class CommandWire:
    """The CDR bytes of the controller's stamped command (:func:`make_command_msg` with a stamp), built without
    rclpy's per-message conversion, as :class:`FixedArrayWire` does for a constant layout: the stamp's digits have a
    fixed width, so they sit at a fixed place in the layout's bytes and are written there for each command.

    The construction checks the bytes on a second stamp and values: read back with ``deserialize_message`` they
    must give the message rclpy would send (compared field by field, not byte by byte: CDR's alignment padding
    need not be zero, and the prefix's came from one serialization). If not (``raw`` False), or for a stamp
    that does not fit the digits, :meth:`payload` fills and returns the message."""

    _PROBE_NS = 1_234_567_890_123_456_789

    def __init__(self, input_mode: str, n_inputs: int) -> None:
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import Float64MultiArray

        self.msg = make_command_msg(input_mode, n_inputs, self._PROBE_NS)
        self._wire = FixedArrayWire(self.msg, n_inputs)
        token = command_stamp_label(self._PROBE_NS).encode()
        prefix = self._wire.prefix
        cut = prefix.find(token)
        self.raw = self._wire.raw and cut > 0 and prefix.count(token) == 1
        if self.raw:
            start = cut + len(COMMAND_STAMP_PREFIX)
            self._head, self._tail = prefix[:start], prefix[start + COMMAND_STAMP_DIGITS:]
            check_ns, check = 987_654_321_000_000_001, [0.25 + i for i in range(n_inputs)]
            back = deserialize_message(self.payload(check_ns, check), Float64MultiArray)
            self._fill(check_ns, check)
            self.raw = _same_array_msg(back, self.msg)

    def _fill(self, stamp_ns: int, values: Sequence[float]) -> Any:
        self.msg.layout.dim[1].label = command_stamp_label(stamp_ns)
        set_float_data(self.msg, values)
        return self.msg

    def payload(self, stamp_ns: int, values: Sequence[float]) -> Any:
        """What to publish for the command ``values`` answering the sample stamped ``stamp_ns``."""
        data = array.array("d", values)
        if len(data) != self._wire.n_values:
            raise ValueError(f"{len(data)} values for a command of {self._wire.n_values}")
        if not self.raw or not 0 <= stamp_ns < 10**COMMAND_STAMP_DIGITS:
            return self._fill(stamp_ns, data)
        return b"".join((self._head, b"%019d" % stamp_ns, self._tail, data.tobytes()))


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


class JointStateWire:
    """The CDR bytes of a ``JointState`` with fixed joint names, an empty ``frame_id`` and n values in each of
    position, velocity and effort, built without rclpy's per-message conversion (see :class:`FixedArrayWire`).

    The wire form is: encapsulation, stamp (int32 sec, uint32 nanosec), then constant bytes (frame_id, names,
    the first count), the positions, constant bytes (padding, count), the velocities, likewise the efforts. The
    constant pieces are cut from one serialized probe whose values are located in it, and the construction checks
    the result against ``serialize_message`` on a second probe; if that fails (``raw`` False), or if a call has
    other lengths, :meth:`payload` fills and returns the message (:func:`set_joint_state`) instead.
    """

    _STAMP = struct.Struct("<iI")

    def __init__(self, names: Sequence[str]) -> None:
        from rclpy.serialization import serialize_message

        self.msg = make_joint_state_msg(names)
        n = self.n = len(names)
        probes = [array.array("d", [(k + 1) * 1.0e-300 * (1.0 + i / 7.0) for i in range(n)]) for k in range(3)]
        set_joint_state(self.msg, 1_234_567_890_123_456_789, *probes)
        wire = serialize_message(self.msg)
        self.raw = False
        cuts = [wire.find(p.tobytes()) for p in probes] if n else [-1]
        if n and all(c > 12 for c in cuts) and cuts == sorted(cuts):
            self._head = wire[:4]
            self._mids = (wire[12:cuts[0]], wire[cuts[0] + 8 * n:cuts[1]], wire[cuts[1] + 8 * n:cuts[2]])
            self.raw = True
            check = [array.array("d", [0.25 + i + 10 * k for i in range(n)]) for k in range(3)]
            set_joint_state(self.msg, 987_654_321_000_000_001, *check)
            self.raw = self.payload(987_654_321_000_000_001, *check) == serialize_message(self.msg)

    def payload(self, t_ns: int, position: Sequence[float], velocity: Sequence[float],
                effort: Sequence[float]) -> Any:
        """What to publish for a sample at ``t_ns`` (ROS time, ns): the wire bytes, or the filled message."""
        n = self.n
        if not self.raw or len(position) != n or len(velocity) != n or len(effort) != n:
            set_joint_state(self.msg, t_ns, position, velocity, effort)
            return self.msg
        m0, m1, m2 = self._mids
        return b"".join((self._head, self._STAMP.pack(*divmod(int(t_ns), NS_PER_S)), m0,
                         array.array("d", position).tobytes(), m1, array.array("d", velocity).tobytes(), m2,
                         array.array("d", effort).tobytes()))


def parse_joint_state(msg: Any, joint_names: Sequence[str]) -> tuple[int, tuple[float, ...]]:
    """(stamp_ns, position) of a ``/joint_states`` sample if it is one of the plant with ``joint_names``.

    Refused (:class:`JointStateError` with its reason): names that are not exactly ``joint_names`` in order
    (``wrong_names``), a position array of another length or velocity/effort arrays that are neither empty nor
    of that length (``wrong_length``), a non-finite position (``non_finite``; velocity and effort are not used
    by the controller and not checked for finiteness). Stamps are checked by the caller, which knows its clock.
    """
    names = tuple(msg.name)
    if names != tuple(joint_names):
        raise JointStateError(f"joint names {list(names)!r}; expected {list(joint_names)!r}", "wrong_names")
    n = len(joint_names)
    position = tuple(float(v) for v in msg.position)
    if len(position) != n:
        raise JointStateError(f"{len(position)} positions for {n} joint(s)", "wrong_length")
    for field_name in ("velocity", "effort"):
        m = len(getattr(msg, field_name))
        if m not in (0, n):
            raise JointStateError(f"{m} {field_name} values for {n} joint(s)", "wrong_length")
    for v in position:
        if not math.isfinite(v):
            raise JointStateError(f"position {v!r} is not finite", "non_finite")
    return stamp_ns(msg.header.stamp), position


def read_joint_state(msg: Any) -> tuple[int, tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """(stamp_ns, position, velocity, effort) of a JointState; empty fields give empty tuples."""
    return (stamp_ns(msg.header.stamp), tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


# -- records ----------------------------------------------------------------------------------------------


def _set_dims(msg: Any, dims: Sequence[tuple[str, int, int]], data_offset: int) -> None:
    from std_msgs.msg import MultiArrayDimension

    msg.layout.dim = [MultiArrayDimension(label=label, size=size, stride=stride) for label, size, stride in dims]
    msg.layout.data_offset = data_offset


def make_record_msg(layout: RecordLayout) -> Any:
    """A Float64MultiArray whose layout names the record's fields (reuse it; refill ``data`` each time)."""
    from std_msgs.msg import Float64MultiArray

    msg = Float64MultiArray()
    _set_dims(msg, layout.dims(), 0)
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


# -- reference preview ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Preview:
    """Reference samples ahead of time, decoded from a ``/reference`` message.

    Sample i holds, per controlled joint, the reference and its derivatives (rad, rad/s, ...) at experiment time
    ``t_first_s + i * dt_s``; ``values`` is flat, row-major (samples, joints, derivatives).
    """

    origin_ns: int
    t_first_s: float
    dt_s: float
    n_samples: int
    n_joints: int
    n_derivatives: int
    values: Sequence[float]

    @property
    def t_last_s(self) -> float:
        return self.t_first_s + (self.n_samples - 1) * self.dt_s

    def covers(self, t_s: float) -> bool:
        return self.t_first_s - _EPS <= t_s <= self.t_last_s + self.dt_s + _EPS

    def sample(self, i: int) -> tuple[tuple[float, ...], ...]:
        """Sample ``i`` as a tuple per joint of (r, r', ...)."""
        d = self.n_derivatives
        base = i * self.n_joints * d
        v = self.values
        return tuple(tuple(v[base + j * d + k] for k in range(d)) for j in range(self.n_joints))

    def at(self, t_s: float) -> tuple[tuple[tuple[float, ...], ...], bool]:
        """(reference per joint at experiment time ``t_s``, whether the preview covered ``t_s``)."""
        d = self.n_derivatives
        v = self.values
        pos = (t_s - self.t_first_s) / self.dt_s
        if not (-_EPS <= pos <= self.n_samples + _EPS):
            i = 0 if pos < 0.0 else self.n_samples - 1
            base = i * self.n_joints * d
            held = tuple((v[base + j * d],) + (0.0,) * (d - 1) for j in range(self.n_joints))
            return held, False
        i = min(max(math.floor(pos + _EPS), 0), self.n_samples - 1)
        tau = t_s - (self.t_first_s + i * self.dt_s)
        if abs(tau) < 1.0e-12:
            return self.sample(i), True
        base = i * self.n_joints * d
        out = []
        for j in range(self.n_joints):
            c = v[base + j * d : base + (j + 1) * d]
            derivs = []
            for k in range(d):
                acc = 0.0
                term = 1.0
                for m in range(d - k):
                    acc += c[k + m] * term
                    term *= tau / (m + 1)
                derivs.append(acc)
            out.append(tuple(derivs))
        return tuple(out), True


def _preview_values(origin_ns: int, t_first_s: float, dt_s: float,
                    samples: Any) -> tuple[list[tuple[str, int, int]], np.ndarray]:
    """(dims, data as a float array) of a preview message; ``samples[i][j][k]`` = k-th derivative of joint j at
    sample i (nested sequences, or an array of shape (samples, joints, derivatives))."""
    if not dt_s > 0.0:
        raise PreviewError(f"preview sample period {dt_s!r} must be positive")
    if len(samples) == 0:
        raise PreviewError("a preview needs at least one sample")
    try:
        arr = np.asarray(samples, dtype=float)
    except ValueError as err:   # ragged
        raise PreviewError("every preview sample needs the same joints and derivatives") from err
    if arr.ndim != 3:
        raise PreviewError("every preview sample needs the same joints and derivatives")
    n, n_joints, n_der = arr.shape
    sec, nanosec = split_ns(origin_ns)
    data = np.concatenate([(float(sec), float(nanosec), float(t_first_s), float(dt_s)), arr.ravel()])
    labels = PREVIEW_DIM_LABELS
    dims = [(labels[0], n, n * n_joints * n_der), (labels[1], n_joints, n_joints * n_der), (labels[2], n_der, n_der)]
    return dims, data


def preview_data(origin_ns: int, t_first_s: float, dt_s: float,
                 samples: Any) -> tuple[list[tuple[str, int, int]], list[float]]:
    """(dims, data) of a preview message; ``samples[i][j][k]`` = k-th derivative of joint j at sample i."""
    dims, data = _preview_values(origin_ns, t_first_s, dt_s, samples)
    return dims, data.tolist()


def make_preview_msg(origin_ns: int, t_first_s: float, dt_s: float, samples: Any) -> Any:
    from std_msgs.msg import Float64MultiArray

    dims, data = _preview_values(origin_ns, t_first_s, dt_s, samples)
    msg = Float64MultiArray()
    _set_dims(msg, dims, PREVIEW_HEADER_SIZE)
    msg.data = array.array("d", data.tobytes())
    return msg


def read_preview(msg: Any) -> Preview:
    """Decode a ``/reference`` message; :class:`PreviewError` if its layout is not a preview."""
    dims = msg.layout.dim
    labels = tuple(d.label for d in dims)
    if labels != PREVIEW_DIM_LABELS:
        raise PreviewError(f"preview dimensions are {labels}; expected {PREVIEW_DIM_LABELS}")
    if int(msg.layout.data_offset) != PREVIEW_HEADER_SIZE:
        raise PreviewError(f"preview data_offset {msg.layout.data_offset}; expected {PREVIEW_HEADER_SIZE}")
    n, n_joints, n_der = (int(d.size) for d in dims)
    data = msg.data
    if len(data) != PREVIEW_HEADER_SIZE + n * n_joints * n_der or n < 1:
        raise PreviewError(f"preview of {n}x{n_joints}x{n_der} samples carries {len(data)} values")
    if n_joints < 1 or n_der < 1:
        raise PreviewError(f"preview of {n}x{n_joints}x{n_der} samples: needs at least one joint and one value")
    dt_s = float(data[3])
    if not (dt_s > 0.0 and math.isfinite(dt_s)):
        raise PreviewError(f"preview sample period {dt_s!r} must be positive and finite")
    sec, nanosec, t_first_s = float(data[0]), float(data[1]), float(data[2])
    if not (math.isfinite(sec) and sec == int(sec) and 0.0 <= sec < 2.0**62 / NS_PER_S):
        raise PreviewError(f"preview origin_sec {sec!r} is not a whole number of seconds in range")
    if not (math.isfinite(nanosec) and nanosec == int(nanosec) and 0.0 <= nanosec < NS_PER_S):
        raise PreviewError(f"preview origin_nanosec {nanosec!r} is not a whole number in [0, 1e9)")
    if not math.isfinite(t_first_s):
        raise PreviewError(f"preview t_first_s {t_first_s!r} is not finite")
    values = data[PREVIEW_HEADER_SIZE:]
    if isinstance(values, np.ndarray):
        values = values.tolist()
    if not all(map(math.isfinite, values)):
        raise PreviewError("preview samples hold non-finite values")
    return Preview(join_ns(sec, nanosec), t_first_s, dt_s, n, n_joints, n_der, values)
