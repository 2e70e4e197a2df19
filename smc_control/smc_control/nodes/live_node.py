"""The live node (executable ``live``): the running bench over the Foxglove WebSocket protocol, and its parameters
from the same panel.

A ``foxglove-sdk`` WebSocket server on ``address``:``port`` (default 127.0.0.1:8765, loopback unless another
address is named) advertises one JSON channel per stream, each with a JSON schema of named fields
(:func:`smc_control.live.schemas`): the controller's state (``controller/state``: position, velocity estimate,
reference and its rate, tracking error, sliding variable and rate, command and its unit, saturation, the law and
its gains), the plant's joint states, the reference preview's first sample (the reference and its derivatives),
the plant's diagnostics (rates, stale share, watchdog, command age), the input faults of the plant and the
controller as they are counted, and ``/diagnostics``. Every name is relative: the node serves the bench of its
namespace.

Off the loop's path: the 1 kHz streams (state, joint states) and the preview are read only while a client is
subscribed to their channel (without one the live node has no reader on them: the writers send it nothing), by
readers no executor runs (:class:`smc_msgs_py.spinning.LatestReader`, best
effort, :data:`LIVE_READ_DEPTH` deep: a reader that falls behind loses samples, it never slows a writer), drained
every :data:`TICK_S` and decimated to ``live_rate_hz`` by taking samples (:class:`smc_control.live.Decimator`).
What a client can cost the server is bounded (:data:`smc_control.live.QUEUED_BYTES_BOUND`). The process never
takes the loop's real-time priority and runs niced (:data:`LIVE_NICE`): under contention it falls behind and
loses samples, the loop does not.

Status messages: a watchdog trip (warning), two command sources on the plant's input (error), new input faults
(warning), a ``/diagnostics`` status above OK (its level); a parameter refused from the panel (error, with the
node's reason). The parameters capability serves the controller's, plant's and reference's parameters as
``NODE.NAME`` (:mod:`smc_control.nodes.live_params`).

Parameters (:func:`smc_control.live.live_parameter_specs`): ``live_rate_hz`` (settable while running),
``address``, ``port``.
"""

from __future__ import annotations

import contextlib
import functools
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import foxglove
from diagnostic_msgs.msg import DiagnosticArray
from foxglove.websocket import Capability, StatusLevel
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_control import live
from smc_control.nodes.live_params import PanelListener, ParameterBridge
from smc_msgs_py import topics
from smc_msgs_py.conversions import read_joint_state, read_record
from smc_msgs_py.faults import INPUT_FAULT_TOPICS, InputFaults
from smc_msgs_py.layouts import UNIT_LABEL_MODES
from smc_msgs_py.node_util import run_node
from smc_msgs_py.preview import read_preview
from smc_msgs_py.realtime import RT_PRIORITY_ENV
from smc_msgs_py.ros_params import ParameterHost
from smc_msgs_py.schema import ParameterError
from smc_msgs_py.spinning import LatestReader

__all__ = ["LIVE_READ", "TOPICS", "LiveNode", "main"]

TICK_S = 0.01
LIVE_READ_DEPTH = 50
"""Samples a live reader holds between two drains (five ticks of a 1 kHz stream)."""
LIVE_READ = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=LIVE_READ_DEPTH,
                       reliability=ReliabilityPolicy.BEST_EFFORT)
SLOW_READ = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
LIVE_FAULTS = ("state:malformed", "joint_states:malformed", "reference:malformed", "plant_diagnostics:malformed",
               "input_faults:malformed", "message:oversized", "panel:refused")
TOPICS = {"state": "controller/state", "joint_states": "joint_states", "reference": "reference",
          "plant_diagnostics": "plant/diagnostics", "faults": "faults", "diagnostics": topics.DIAGNOSTICS}
"""Channel key -> its topic (relative: in the node's namespace; the channel carries the resolved name)."""
_LEVELS = {live.INFO: StatusLevel.Info, live.WARNING: StatusLevel.Warning, live.ERROR: StatusLevel.Error}


@dataclass
class _Stream:
    """A fast stream: its reader exists only while a client is subscribed to its channel."""

    key: str
    msg_type: Any
    topic: str
    channel: Any
    send: Callable[[Any], None]
    reader: LatestReader | None = None


class LiveNode(Node):
    """``live``: see the module docstring."""

    def __init__(self) -> None:
        super().__init__(live.LIVE_NODE)
        self.params = ParameterHost(self, live.live_parameter_specs(), lambda values, changed: None, self._apply)
        values = self.params.values
        self.decimators: dict[str, live.Decimator] = {}
        self.status = live.StatusTracker()
        self.faults = InputFaults(LIVE_FAULTS, self.get_logger().warning, time.monotonic)
        self.command_unit = ""
        self.subscribers: dict[int, int] = {}
        self.set_limit = live.RateLimit(live.MAX_SETS_PER_S)
        self.fox = foxglove.Context()
        self.channels = {key: foxglove.Channel(self.resolve_topic_name(TOPICS[key]), schema=schema,
                                               context=self.fox) for key, schema in live.schemas().items()}
        self.bridge = ParameterBridge(self.get_namespace())
        address, port = str(values["address"]), int(values["port"])
        try:
            self.server = foxglove.start_server(
                name=f"smc bench {self.get_namespace()}", host=address, port=port,
                capabilities=[Capability.Parameters], server_listener=PanelListener(self),
                message_backlog_size=live.BACKLOG_MESSAGES, context=self.fox)
        except Exception as err:  # the SDK raises its own error types for an address it cannot listen on
            self.bridge.close()
            raise ParameterError(f"live: cannot listen on {address}:{port}: {err}") from None
        self.streams = [_Stream(key, msg_type, TOPICS[key], self.channels[key], send) for key, msg_type, send in (
            ("state", Float64MultiArray, self._send_state), ("joint_states", JointState, self._send_joints),
            ("reference", Float64MultiArray, self._send_reference))]
        self._apply(None, values, ())
        self._commands: LatestReader | None = None
        self.create_subscription(Float64MultiArray, TOPICS["plant_diagnostics"], self._on_plant_diagnostics,
                                 SLOW_READ)
        for node, topic in INPUT_FAULT_TOPICS.items():
            self.create_subscription(Float64MultiArray, topics.relative(topic),
                                     functools.partial(self._on_faults, node), SLOW_READ)
        self.create_subscription(DiagnosticArray, TOPICS["diagnostics"], self._on_diagnostics, SLOW_READ)
        self.create_timer(TICK_S, self._tick)
        self.get_logger().info(f"live view on ws://{values['address']}:{self.server.port} (Foxglove WebSocket "
                               f"protocol, foxglove.sdk.v1), {values['live_rate_hz']:g} Hz; parameters of "
                               f"{', '.join(live.PARAMETER_NODES)} as NODE.NAME")

    def _apply(self, _: Any, values: dict[str, Any], changed: tuple[str, ...]) -> None:
        rate = float(values["live_rate_hz"])
        for s in self.streams:
            self.decimators.setdefault(s.key, live.Decimator(rate)).set_rate(rate)

    def watched(self, channel: Any) -> bool:
        return self.subscribers.get(channel.id(), 0) > 0

    def _log(self, key: str, message: dict[str, Any], log_time_ns: int | None = None) -> None:
        data = live.encode(message)
        if data is None:
            self.faults.count("message:oversized", f"{key} message over {live.MAX_MESSAGE_BYTES} bytes not sent")
            return
        self.channels[key].log(data, log_time=log_time_ns if log_time_ns is not None else time.time_ns())

    def publish_status(self, changes: Sequence[live.StatusChange]) -> None:
        if self.bridge.closing.is_set():  # the server is stopping
            return
        for key, level, text in changes:
            if level is None:
                self.server.remove_status([key])
            else:
                self.server.publish_status(text, _LEVELS[level], id=key)

    # -- the fast streams ---------------------------------------------------------------------------------------
    def _tick(self) -> None:
        for s in self.streams:
            wanted = self.watched(s.channel)
            if wanted and s.reader is None:
                s.reader = LatestReader(self, s.msg_type, s.topic, LIVE_READ)
            elif not wanted and s.reader is not None:
                s.reader.destroy()  # unmatched: the writers send this process nothing more
                s.reader = None
            if s.reader is None:
                continue
            decimator = self.decimators[s.key]
            while (got := s.reader.take()) is not None:
                data, info = got
                if not decimator.take(int(info["received_timestamp"])):
                    continue
                try:
                    s.send(deserialize_message(data, s.msg_type))
                except Exception as err:  # a malformed message: rclpy and the decoders raise assorted types
                    self.faults.count(f"{s.key}:malformed", f"{s.topic} refused: {err}")
        self._read_command_unit()

    def _read_command_unit(self) -> None:
        """The unit of the controller's commands, from the first one (only while the state is watched)."""
        if self.command_unit or self.streams[0].reader is None:
            return
        if self._commands is None:
            self._commands = LatestReader(self, Float64MultiArray, "controller/commands", SLOW_READ)
        got = self._commands.take()
        if got is not None:
            msg = deserialize_message(got[0], Float64MultiArray)
            label = str(msg.layout.dim[0].label) if msg.layout.dim else ""
            self.command_unit = label if label in UNIT_LABEL_MODES else "unlabelled"
            self._commands.destroy()  # the unit is known: no 1 kHz reader of the loop's commands stays
            self._commands = None

    def _send_state(self, msg: Float64MultiArray) -> None:
        fields = read_record(msg)
        out = live.controller_state_message(fields, self.command_unit)
        stamp = out.get("stamp_s")
        self._log("state", out, round(stamp * 1e9) if stamp is not None else None)

    def _send_joints(self, msg: JointState) -> None:
        t_ns, position, velocity, effort = read_joint_state(msg)
        self._log("joint_states", live.joint_state_message(t_ns, list(msg.name), position, velocity, effort), t_ns)

    def _send_reference(self, msg: Float64MultiArray) -> None:
        p = read_preview(msg)
        self._log("reference", live.reference_message(p.t_first_s, p.dt_s, p.n_samples, p.sample(0)))

    # -- the slow streams ---------------------------------------------------------------------------------------
    def _on_plant_diagnostics(self, msg: Float64MultiArray) -> None:
        try:
            out = live.plant_diagnostics_message(read_record(msg))
        except (ValueError, TypeError, KeyError) as err:
            self.faults.count("plant_diagnostics:malformed", f"plant diagnostics refused: {err}")
            return
        self.publish_status(self.status.plant(out))
        self._log("plant_diagnostics", out)

    def _on_faults(self, node: str, msg: Float64MultiArray) -> None:
        try:
            out = live.faults_message(node, read_record(msg), 0)
        except (ValueError, TypeError, KeyError) as err:
            self.faults.count("input_faults:malformed", f"{node} input faults refused: {err}")
            return
        out["new"], changes = self.status.faults(out)
        self.publish_status(changes)
        self._log("faults", out)

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        ns = self.get_namespace().rstrip("/")
        own = [s for s in msg.status if s.name.startswith(ns + "/")]
        if not own:
            return
        rows = [(s.name, s.level[0] if isinstance(s.level, bytes) else int(s.level), s.message, s.hardware_id,
                 {kv.key: kv.value for kv in s.values}) for s in own]
        self.publish_status(self.status.diagnostics([(n, lv, m) for n, lv, m, _, _ in rows]))
        self._log("diagnostics", live.diagnostics_message(self.get_clock().now().nanoseconds, rows))

    def destroy_node(self) -> None:
        # the panel's calls in flight give up first: the server's stop waits for its callbacks to return
        self.bridge.closing.set()
        self.server.stop()
        self.bridge.close()
        for reader in [s.reader for s in self.streams] + [self._commands]:
            if reader is not None:
                reader.destroy()
        super().destroy_node()


LIVE_NICE = 19
"""The live node yields the CPU to the loop: never the loop's real-time priority, and the lowest normal priority
(nice 19). Under the default policy a nice-0 loop then outweighs it about 68 to 1 on a busy CPU (nice 10: 9 to 1)."""


def lower_priority(nice: int = LIVE_NICE) -> None:
    """Every thread of this process at ``nice`` (Linux's nice is a thread's: the imports' threads, OpenBLAS's say,
    do not follow the main thread's ``os.nice``; threads started later inherit their starter's)."""
    for tid in os.listdir("/proc/self/task"):
        with contextlib.suppress(OSError):  # a thread that ended meanwhile
            os.setpriority(os.PRIO_PROCESS, int(tid), nice)


def main(args: Sequence[str] | None = None) -> int:
    os.environ[RT_PRIORITY_ENV] = "0"  # run_node would give it the loop's SCHED_FIFO priority under smc run
    lower_priority()
    return run_node(LiveNode, args)


if __name__ == "__main__":
    sys.exit(main())
