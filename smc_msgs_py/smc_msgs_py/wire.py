"""The CDR bytes of the messages a 1 kHz loop publishes, built without rclpy's per-message conversion.

``Publisher.publish`` sends ``bytes`` as the serialized message unchanged, so a publisher that knows which bytes
of its message never change (the layout, the joint names) builds those once and writes only the values (and the
stamp) for each message. Each builder checks its bytes against ``serialize_message`` on this machine when it is
made, and publishes the filled message the ordinary way if they differ (``raw`` False).
"""

from __future__ import annotations

import array
import math
import struct
from collections.abc import Sequence
from typing import Any

from smc_msgs_py.conversions import (
    NS_PER_S,
    command_stamp_label,
    make_command_msg,
    make_joint_state_msg,
    set_float_data,
    set_joint_state,
)
from smc_msgs_py.layouts import COMMAND_STAMP_DIGITS, COMMAND_STAMP_PREFIX

__all__ = ["CommandWire", "FixedArrayWire", "JointStateWire"]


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
