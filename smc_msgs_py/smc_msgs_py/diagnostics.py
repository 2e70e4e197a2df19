"""Standard ROS diagnostics: ``diagnostic_msgs/DiagnosticArray`` on ``/diagnostics`` (absolute, the convention
that rqt_robot_monitor and diagnostic aggregators read), one status per node, published at 1 Hz.

A node keeps a :class:`DiagnosticsPublisher` and calls :meth:`DiagnosticsPublisher.publish` with its level, a
one-line message and its key values (rate, stale fraction, watchdog state, fault counts); the status is named
by the node's fully qualified name (``/bench1/plant``) so benches side by side stay apart, and
``hardware_id`` is the plant model. Values are strings, as the message wants (floats with 6 significant
digits). The node's own records (``~/diagnostics``, ``~/input_faults``) keep the full detail for bags.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from smc_msgs_py import qos, topics

__all__ = ["DIAGNOSTICS_PERIOD_S", "ERROR", "OK", "WARN", "DiagnosticsPublisher", "diagnostic_status"]

DIAGNOSTICS_PERIOD_S = 1.0
OK, WARN, ERROR = 0, 1, 2
"""Levels (``DiagnosticStatus.OK``, ``WARN``, ``ERROR``)."""


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_text(v) for v in value) + "]"
    return str(value)


def diagnostic_status(name: str, hardware_id: str, level: int, message: str, values: Mapping[str, Any]) -> Any:
    """A ``diagnostic_msgs/DiagnosticStatus`` with the values as key/value strings."""
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    status = DiagnosticStatus()
    status.level = bytes([int(level)])
    status.name = name
    status.message = message
    status.hardware_id = hardware_id
    status.values = [KeyValue(key=str(k), value=_text(v)) for k, v in values.items()]
    return status


class DiagnosticsPublisher:
    """``/diagnostics`` for one node: a 1 Hz timer on the steady clock (also in lockstep) calls ``collect()``,
    which returns (level, message, values)."""

    def __init__(self, node: Any, hardware_id: str, collect: Any) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.clock import Clock, ClockType

        self._node = node
        self._array = DiagnosticArray
        self.name = topics.node_fqn(node.get_name(), node.get_namespace())
        self.hardware_id = hardware_id
        self._collect = collect
        self._pub = node.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, qos.SLOW_PUBLISH)
        self._timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.published = 0

    def publish(self) -> None:
        level, message, values = self._collect()
        msg = self._array()
        msg.header.stamp = self._node.get_clock().now().to_msg()
        msg.status = [diagnostic_status(self.name, self.hardware_id, level, message, values)]
        self._pub.publish(msg)
        self.published += 1
