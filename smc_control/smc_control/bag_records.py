"""The project's records in a bag as named message types: recorded from their wire form, read back as arrays.

On the wire the records and the command are ``std_msgs/Float64MultiArray`` (:mod:`smc_msgs_py.layouts`); in the
bag they are the ``smc_msgs`` types of :mod:`smc_msgs_py.record_types`, whose definitions (made from the layouts'
field tables) are registered in the shared Jazzy typestore here (:func:`register`) and embedded in the bag. The
recorder converts each delivered message (:func:`converter_for`, :class:`RecordConverter`: ``rosbags``'
CDR deserializer and serializer, with a copy of the bytes for the command, whose wire form is the tail of its
bag form); the readers flatten a record back into the labels and values a ``Float64MultiArray`` record has
(:func:`flat_record`), so :mod:`smc_control.bags` gives the same series for a bag recorded before and after.
No rclpy.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from rosbags.typesys import get_types_from_msg
from rosbags.typesys.store import Typestore

from smc_msgs_py.conversions import read_record
from smc_msgs_py.errors import SmcError
from smc_msgs_py.layouts import (
    COMMAND_STAMP_DIGITS,
    COMMAND_STAMP_PREFIX,
    CONTROLLER_STATE_FIELDS,
    GAIN_PREFIX,
    PLANT_DIAGNOSTICS_FIELDS,
)
from smc_msgs_py.record_types import (
    COMMAND_TYPE,
    CONTROLLER_STATE_TYPE,
    FAULT_COUNT_TYPE,
    GAIN_TYPE,
    INPUT_FAULTS_TYPE,
    PLANT_DIAGNOSTICS_TYPE,
    STAMP_FIELD,
    msg_definitions,
    record_type_of_topic,
    scalar_fields,
)

__all__ = ["FLOAT64_MULTI_ARRAY", "RECORD_MSGTYPES", "RecordConverter", "RecordError", "converter_for",
           "flat_record", "record_fields", "register", "schema_text"]

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
RECORD_MSGTYPES = (CONTROLLER_STATE_TYPE, PLANT_DIAGNOSTICS_TYPE, INPUT_FAULTS_TYPE)
"""The bag types of the records (:func:`flat_record` reads them back); the command's is ``COMMAND_TYPE``."""
NS_PER_S = 1_000_000_000
PLANS = 4
"""Layouts a record converter keeps the plan of (a topic's records have one, or a few when the law changes)."""
# a CDR std_msgs/Header with an empty frame_id: sec, nanosec, the string's length 1 and its NUL, padded to 16
# bytes, so that the Float64MultiArray that follows keeps its alignment (every offset moves by 16)
_HEADER = struct.Struct("<iIIB3x")

_FIELDS: dict[str, dict[str, bool]] = {
    CONTROLLER_STATE_TYPE: scalar_fields(CONTROLLER_STATE_FIELDS),
    PLANT_DIAGNOSTICS_TYPE: scalar_fields(PLANT_DIAGNOSTICS_FIELDS),
    INPUT_FAULTS_TYPE: {"total": True},
}
"""Each record type's fields after the header (name -> one value), in the wire record's order."""


class RecordError(SmcError, ValueError):
    """A message on a record topic that is not the record it should be (the recorder refuses and counts it)."""


def register(typestore: Typestore) -> None:
    """Add the ``smc_msgs`` types to ``typestore`` (a no-op when they are there)."""
    if COMMAND_TYPE in typestore.fielddefs:
        return
    types: dict[str, Any] = {}
    for msgtype, text in msg_definitions().items():
        types.update(get_types_from_msg(text, msgtype))
    typestore.register(types)


def prepare(typestore: Typestore) -> None:
    """:func:`register`, and rosbags' (de)serializers of every type a conversion uses built now: rosbags builds one at
    its first use (about 10 ms for ``ControllerState`` and 5 ms for ``Float64MultiArray`` here), which on the first
    record would hold up the process it runs in once (the loop's, when the bench is composed). The recorder calls
    this when it starts, before any message arrives."""
    register(typestore)
    for msgtype in (FLOAT64_MULTI_ARRAY, COMMAND_TYPE, CONTROLLER_STATE_TYPE, PLANT_DIAGNOSTICS_TYPE,
                    INPUT_FAULTS_TYPE):
        typestore.get_msgdef(msgtype)


def schema_text(typestore: Typestore, msgtype: str) -> str:
    """The ``ros2msg`` schema of a type as rosbag2 embeds it: its ``.msg`` text (comments kept, for a ``smc_msgs``
    type) and every type it uses, each after a ``MSG: pkg/Name`` line."""
    generated = typestore.generate_msgdef(msgtype, ros_version=2)[0]
    own = msg_definitions().get(msgtype)
    if own is None:
        return generated
    sep = "=" * 80 + "\n"
    _, _, deps = generated.partition(sep)
    return own + (sep + deps if deps else "")


def _stamp(t_s: float) -> tuple[int, int]:
    """A float stamp (s) -> (sec, nanosec); NaN or out of range -> (0, 0)."""
    if not math.isfinite(t_s) or not 0.0 <= t_s < 2.0**31:
        return 0, 0
    sec = math.floor(t_s)
    nanosec = round((t_s - sec) * NS_PER_S)  # the fraction is exact: the nearest ns to the float
    return (sec + 1, 0) if nanosec == NS_PER_S else (sec, nanosec)


def _command_stamp(labels: list[str]) -> tuple[int, int]:
    """The stamp a command's second dimension names (:data:`~smc_msgs_py.layouts.COMMAND_STAMP_PREFIX`), else 0."""
    if len(labels) != 2 or not labels[1].startswith(COMMAND_STAMP_PREFIX):
        return 0, 0
    digits = labels[1][len(COMMAND_STAMP_PREFIX):]
    if len(digits) != COMMAND_STAMP_DIGITS or not (digits.isdigit() and digits.isascii()):
        return 0, 0
    return divmod(int(digits), NS_PER_S)


def _labels_of_cdr(raw: bytes | memoryview, limit: int = 2) -> list[str]:
    """The first ``limit`` layout labels of a CDR ``Float64MultiArray`` (all of them when it has more than
    ``limit``: none). Reads only the labels, so a command of many dimensions costs nothing more."""
    buf = bytes(raw[: 4 + 4 + limit * 64]) if len(raw) > 4 + 4 + limit * 64 else bytes(raw)
    (n,) = struct.unpack_from("<I", buf, 4)
    if n > limit:
        return []
    labels, pos = [], 8
    for _ in range(n):
        (length,) = struct.unpack_from("<I", buf, pos)
        label = buf[pos + 4 : pos + 4 + length - 1]
        if len(label) != length - 1:
            return []
        labels.append(label.decode("utf8", "replace"))
        pos += 4 + length
        pos = pos + (-(pos - 4) % 4) + 8  # align the size's offset (from the CDR body's start), size and stride
    return labels


class _Plan:
    """The bag bytes of a record whose layout does not change, put together from its wire bytes.

    A wire record is a constant prefix (its layout) and its values (``data``, the message's last member); in the
    named type the same values follow ``header`` in the same order, between constant bytes (array lengths,
    padding, the gains' names). So the named bytes are the header (from the ``stamp_s`` value), then constant
    pieces and slices of the wire bytes. The pieces are found from ``rosbags``' own serialization of a probe
    (distinct values) and the plan is kept only when it gives ``rosbags``' bytes for the probe and for the
    message it was made from (as :class:`smc_msgs_py.wire.FixedArrayWire` is checked against rclpy's).
    """

    def __init__(self, prefix: bytes, size: int, stamp_at: int, pieces: list[tuple[bytes, int, int]],
                 tail: bytes) -> None:
        self.prefix, self.size, self.stamp_at, self.pieces, self.tail = prefix, size, stamp_at, pieces, tail

    def fits(self, raw: bytes) -> bool:
        return len(raw) == self.size and raw.startswith(self.prefix)

    def build(self, raw: bytes) -> bytes:
        sec, nanosec = _stamp(struct.unpack_from("<d", raw, self.stamp_at)[0])
        parts = [raw[:4], _HEADER.pack(sec, nanosec, 1, 0)]
        for gap, start, end in self.pieces:
            parts.append(gap)
            parts.append(raw[start:end])
        parts.append(self.tail)
        return b"".join(parts)

    @classmethod
    def made(cls, raw: bytes, n: int, stamp_index: int, convert: Callable[[bytes], bytes]) -> _Plan | None:
        """The plan of ``raw`` (``n`` values, ``stamp_s`` the ``stamp_index``-th) that ``convert`` (the
        ``rosbags`` way) converts; None when it would not give ``convert``'s bytes."""
        cut = len(raw) - 8 * n
        if cut <= 4:
            return None
        probe_values = [2.0**40 + k + 0.5 for k in range(n)]
        probe_values[stamp_index] = 1.25
        probe = raw[:cut] + struct.pack(f"<{n}d", *probe_values)
        try:
            out = convert(probe)
        except RecordError:  # the values are not the message's last bytes
            return None
        pieces: list[tuple[bytes, int, int]] = []
        pos = 4 + _HEADER.size
        for k in range(n):
            if k == stamp_index:
                continue
            at = out.find(struct.pack("<d", probe_values[k]), pos)
            if at < 0:
                return None
            start = cut + 8 * k
            if at == pos and pieces and pieces[-1][2] == start:  # the next value right after: one slice
                pieces[-1] = (pieces[-1][0], pieces[-1][1], start + 8)
            else:
                pieces.append((out[pos:at], start, start + 8))
            pos = at + 8
        plan = cls(raw[:cut], len(raw), cut + 8 * stamp_index, pieces, out[pos:])
        return plan if plan.build(probe) == out and plan.build(raw) == convert(raw) else None


class RecordConverter:
    """A wire ``Float64MultiArray`` message (CDR bytes) -> the bytes of its ``smc_msgs`` type (:attr:`msgtype`).

    A command converts whatever it holds (its layout and data copied as they are; the stamp from its
    ``stamp_ns=`` label). A record must carry its layout's fields (``stamp_s`` first, each field's stride its
    offset; the controller's records the gains as ``gain:<name>`` fields after the others): else
    :class:`RecordError`.
    """

    def __init__(self, msgtype: str, typestore: Typestore) -> None:
        register(typestore)
        self.msgtype = msgtype
        self.typestore = typestore
        self._types = typestore.types
        self._plans: list[_Plan] = []
        """The layouts seen last (at most :data:`PLANS`), each with the plan of its bytes."""
        self._slow: list[tuple[bytes, int]] = []
        """Layouts (prefix, size) that have no plan (converted through ``rosbags`` each time)."""
        self._convert: Callable[[bytes | memoryview], bytes] = (
            self._command if msgtype == COMMAND_TYPE else self._record)

    def __call__(self, raw: bytes | memoryview) -> bytes:
        return self._convert(raw)

    def _command(self, raw: bytes | memoryview) -> bytes:
        if len(raw) < 12 or bytes(raw[:2]) != b"\x00\x01":
            raise RecordError(f"not a little-endian CDR message ({len(raw)} bytes)")
        try:
            sec, nanosec = _command_stamp(_labels_of_cdr(raw))
        except (struct.error, UnicodeDecodeError):
            sec, nanosec = 0, 0
        return b"".join((bytes(raw[:4]), _HEADER.pack(sec, nanosec, 1, 0), raw[4:]))

    def _record(self, raw: bytes | memoryview) -> bytes:
        raw = bytes(raw)
        for plan in self._plans:
            if plan.fits(raw):
                return plan.build(raw)
        for prefix, size in self._slow:
            if len(raw) == size and raw.startswith(prefix):
                return self._serialized(raw)[0]
        out, n, stamp_index = self._serialized(raw)
        made = _Plan.made(raw, n, stamp_index, lambda b: self._serialized(b)[0])
        if made is not None:
            self._plans = [made, *self._plans[: PLANS - 1]]
        else:  # converted the slow way from now on, without trying again
            self._slow = [(raw[: len(raw) - 8 * n], len(raw)), *self._slow[: PLANS - 1]]
        return out

    def _serialized(self, raw: bytes) -> tuple[bytes, int, int]:
        """(the named bytes through ``rosbags``, the number of values, the index of ``stamp_s``)."""
        try:
            wire: Any = self.typestore.deserialize_cdr(raw, FLOAT64_MULTI_ARRAY)
        except Exception as err:  # rosbags raises assorted errors for bytes that are not the type
            raise RecordError(f"not a Float64MultiArray ({err})") from None
        data = np.asarray(wire.data, dtype=np.float64)
        fields: dict[str, Any] = {}
        offset = 0
        for dim in wire.layout.dim:
            size, stride = int(dim.size), int(dim.stride)
            if stride != offset:
                raise RecordError(f"field {dim.label!r}: stride {stride} is not its offset {offset}")
            fields[str(dim.label)] = data[offset : offset + size]
            offset += size
        if offset != data.size:
            raise RecordError(f"the layout covers {offset} values, the message has {data.size}")
        stamp = fields.pop(STAMP_FIELD, None)
        if stamp is None or stamp.size != 1:
            raise RecordError(f"no {STAMP_FIELD} field of one value")
        stamp_index = _offset_of(wire.layout.dim, STAMP_FIELD)
        types = self._types
        sec, nanosec = _stamp(float(stamp[0]))
        header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                              frame_id="")
        values: dict[str, Any] = {"header": header}
        for name, scalar in _FIELDS[self.msgtype].items():
            value = fields.pop(name, None)
            if value is None:
                raise RecordError(f"no {name} field")
            if scalar and value.size != 1:
                raise RecordError(f"field {name}: {value.size} values, one expected")
            values[name] = float(value[0]) if scalar else value
        if self.msgtype == CONTROLLER_STATE_TYPE:
            gains = [types[GAIN_TYPE](name=k[len(GAIN_PREFIX):], value=v) for k, v in fields.items()
                     if k.startswith(GAIN_PREFIX)]
            if len(gains) != len(fields):
                raise RecordError(f"fields {[k for k in fields if not k.startswith(GAIN_PREFIX)]} unknown")
            values["gains"] = gains
        elif self.msgtype == INPUT_FAULTS_TYPE:
            bad = [k for k, v in fields.items() if v.size != 1]
            if bad:
                raise RecordError(f"fault counts {bad} are not one value each")
            values["faults"] = [types[FAULT_COUNT_TYPE](reason=k, count=float(v[0])) for k, v in fields.items()]
        elif fields:
            raise RecordError(f"fields {list(fields)} unknown")
        out = bytes(self.typestore.serialize_cdr(types[self.msgtype](**values), self.msgtype))
        return out, int(data.size), stamp_index


def _offset_of(dims: Any, label: str) -> int:
    offset = 0
    for dim in dims:
        if dim.label == label:
            return offset
        offset += int(dim.size)
    raise KeyError(label)


def converter_for(topic: str, msgtype: str, typestore: Typestore) -> RecordConverter | None:
    """The converter of a topic the recorder writes as a named type (a ``Float64MultiArray`` record or command by
    the end of its name, :func:`smc_msgs_py.record_types.record_type_of_topic`), else None."""
    if msgtype != FLOAT64_MULTI_ARRAY:
        return None
    named = record_type_of_topic(topic)
    return RecordConverter(named, typestore) if named is not None else None


def flat_record(msg: Any, msgtype: str) -> tuple[list[str], list[int], list[float]]:
    """A record read from a bag (one of :data:`RECORD_MSGTYPES`) -> (labels, sizes, values) as its wire
    ``Float64MultiArray`` has them: ``stamp_s`` first (from ``header.stamp``), the fields in order, the gains as
    ``gain:<name>``, the fault counts by reason. (A command's ``layout`` and ``data`` are the wire command's.)"""
    stamp = msg.header.stamp
    labels, sizes, values = [STAMP_FIELD], [1], [stamp.sec + stamp.nanosec / NS_PER_S]
    for name, scalar in _FIELDS[msgtype].items():
        value = getattr(msg, name)
        labels.append(name)
        if scalar:
            sizes.append(1)
            values.append(value)
        else:
            sizes.append(len(value))
            values.extend(value)
    if msgtype == CONTROLLER_STATE_TYPE:
        for gain in msg.gains:
            labels.append(GAIN_PREFIX + gain.name)
            sizes.append(len(gain.value))
            values.extend(gain.value)
    elif msgtype == INPUT_FAULTS_TYPE:
        for fault in msg.faults:
            labels.append(fault.reason)
            sizes.append(1)
            values.append(fault.count)
    return labels, sizes, values


def record_fields(msg: Any, msgtype: str) -> dict[str, np.ndarray]:
    """Every field of one record read from a bag, as :func:`smc_msgs_py.conversions.read_record` gives a wire
    record's (field -> float64 array): a named record (:data:`RECORD_MSGTYPES`) or a ``Float64MultiArray`` one."""
    if msgtype not in RECORD_MSGTYPES:
        return read_record(msg)
    labels, sizes, values = flat_record(msg, msgtype)
    data = np.asarray(values, np.float64)
    out, offset = {}, 0
    for label, size in zip(labels, sizes, strict=True):
        out[label] = data[offset : offset + size]
        offset += size
    return out
