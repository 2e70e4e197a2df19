"""The plant simulator node (executable ``plant``): :class:`smc_plant_sim.loop.PlantLoop` on topics and a clock.

Publishes ``/joint_states`` at ``rate_hz`` and applies the commands of ``/controller/commands``; what the plant
decides is the loop's (:mod:`smc_plant_sim.loop` says how). Real time: a ``PhaseClock`` ticks the plant on the
node's ROS clock (an rclpy timer under an external ``/clock``); each tick takes the newest command itself
(``LatestReader``: no executor runs that subscription, so a flood on the input costs no Python work and cannot
starve the timer), as of its DDS reception time. Lockstep (``lockstep``, docs/timing.md): the plant publishes
``/clock`` and takes every answer as it comes. The nodes publishing commands are counted on the graph every
:data:`SOURCE_CHECK_PERIOD_S` (a node once: a controller restarted under its name is not a second source while its
killed predecessor lingers). Parameters: :mod:`smc_plant_sim.plant_schema` through ``ParameterHost`` (the clock,
``use_sim_time``, fixed once the node runs: ``fixed_clock``); the joints are named ``joint_names``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from typing import Any, cast

from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_msgs_py import qos, topics
from smc_msgs_py.conversions import (
    make_command_msg,
    make_record_msg,
    pack_record,
    parse_stamped_command,
    set_float_data,
)
from smc_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from smc_msgs_py.layouts import plant_diagnostics_layout
from smc_msgs_py.node_util import run_node
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.param_specs import locked
from smc_msgs_py.ros_params import ParameterHost, declare_specs
from smc_msgs_py.schema import replace
from smc_msgs_py.spinning import LatestReader, PhaseClock
from smc_msgs_py.wire import JointStateWire
from smc_plant_sim.loop import Lockstep, PlantLoop
from smc_plant_sim.plant_schema import NODE_SPECS, SAFETY_PARAMETERS, build_plant, plant_parameter_specs

__all__ = ["CLOCK_TOPIC", "PlantNode", "main"]

CLOCK_TOPIC = "/clock"

COMMAND_SLACK_BYTES = 1024
"""A command longer than the plant's own stamped command by more than this is refused unread (``max_bytes``):
a 0.9 MB command of layout dimensions took 55 ms to deserialize (one tick of the plant, holding the GIL)."""

UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
"""What the graph names a publisher whose node it has not learnt yet (rmw)."""

SOURCE_CHECK_PERIOD_S = 0.05
"""How often the plant counts the publishers on its command input (s, steady clock)."""

_LEVELS = {"ok": OK, "warn": WARN, "error": ERROR}


class PlantNode(Node):
    """``plant``: one :class:`~smc_plant_sim.loop.PlantLoop` on topics and a clock; see the module docstring."""

    def __init__(self) -> None:
        super().__init__(topics.PLANT_NODE)
        head = declare_specs(self, {k: NODE_SPECS[k] for k in ("plant", "param_set", "lock_safety", "lockstep")})
        self.plant_name = str(head["plant"])
        specs, self._field_names, self._condition_names = plant_parameter_specs(self.plant_name, str(head["param_set"]))
        if head["lock_safety"]:
            specs = locked(specs, SAFETY_PARAMETERS)
        self.lockstep = bool(head["lockstep"])
        if self.lockstep:  # before the host, which fixes the clock from then on (a change would stamp 0)
            self.set_parameters([Parameter("use_sim_time", value=True)])
        self._params = ParameterHost(self, specs, self._build, self._apply, values=head, fixed_clock=True)
        values = self._params.values
        plant = build_plant(self.plant_name, str(head["param_set"]), {k: values[k] for k in self._field_names},
                            seed=int(values["seed"]))
        for name in self._condition_names - self._field_names:
            plant.set_condition(name, float(values[name]))
        rate_hz = float(values["rate_hz"])
        self._ls = Lockstep(rate_hz, float(values["diagnostics_rate_hz"]), float(values["clock_period_s"]),
                            int(values["lockstep_steps"]), self.get_logger())
        self._now_clock = cast(ROSClock, self.get_clock())
        input_mode, n_inputs = plant.input_mode, len(plant.input_names)

        def decode(data: bytes) -> tuple[tuple[float, ...], int | None]:
            return parse_stamped_command(deserialize_message(data, Float64MultiArray), input_mode, n_inputs)

        # real time: the newest command is taken at each tick, by the plant itself; lockstep: every answer, as it comes
        self._cmd_reader: LatestReader | None = None
        if self.lockstep:
            self.command_topic = self.create_subscription(
                Float64MultiArray, str(values["command_topic"]), self._ls_on_command, qos.LOCKSTEP_READ,
                raw=True).topic_name
        else:
            self._cmd_reader = LatestReader(self, Float64MultiArray, str(values["command_topic"]), qos.LOOP_READ)
            self.command_topic = self._cmd_reader.topic_name
        max_bytes = len(serialize_message(make_command_msg(input_mode, n_inputs, 0))) + COMMAND_SLACK_BYTES
        self.loop = PlantLoop(plant, rate_hz, float(values["command_timeout_s"]), float(values["max_command_age_s"]),
                              decode=decode, max_bytes=max_bytes, log=self.get_logger(), event=self._publish_diag,
                              now_ns=self._now_ns, command_topic=self.command_topic, status_t0_s=time.monotonic())
        self._step, self._watch = self.loop.step, self.loop.watch  # the tick's hot path, bound once

        # /joint_states goes out as CDR bytes built on constant pieces (JointStateWire: same bytes, ~5x cheaper)
        self._js_wire = JointStateWire(values["joint_names"])
        self._diag_layout = plant_diagnostics_layout(n_inputs)
        self._diag_msg = make_record_msg(self._diag_layout)
        self._faults_msg = make_record_msg(self.loop.input_faults.layout)
        self._js_pub = self.create_publisher(JointState, topics.relative(topics.JOINT_STATES),
                                             qos.publish_profile(self.lockstep))
        self._diag_pub = self.create_publisher(Float64MultiArray, "~/diagnostics",
                                               qos.publish_profile(self.lockstep, slow=True))
        self._faults_pub = self.create_publisher(Float64MultiArray, "~/input_faults", qos.SLOW_PUBLISH)
        self._source_endpoints = 0
        # the graph is watched on the steady clock (also in lockstep, where the node's clock is the step counter)
        self._sources_timer = self.create_timer(SOURCE_CHECK_PERIOD_S, self._check_sources,
                                                clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._diagnostics = DiagnosticsPublisher(self, self.plant_name, self._diagnostic_values)
        # real time: a clock that keeps its phase (late ticks caught up, node_util.PhaseClock); under an external
        # /clock (use_sim_time, not lockstep) an rclpy timer on the node's clock, which follows it
        self._phase: PhaseClock | None = None
        if self.get_parameter("use_sim_time").value and not self.lockstep:
            self._timer = self.create_timer(1.0 / rate_hz, self._tick)
        else:
            self._phase = PhaseClock(self, 1.0 / rate_hz, self._tick)
        self._diag_timer = self.create_timer(1.0 / float(values["diagnostics_rate_hz"]), self._on_diag_timer)
        if self.lockstep:
            self._setup_lockstep()
        warn_unknown_overrides(self)
        unit = make_command_msg(input_mode, n_inputs).layout.dim[0].label
        self.get_logger().info(f"plant {self.plant_name} at {rate_hz:g} Hz; takes {input_mode} ({unit}) on "
                               f"{self.command_topic}; watchdog {self.loop.command_timeout_s:g} s; run-time "
                               f"conditions: {', '.join(sorted(self._condition_names)) or 'none'}")

    # -- time and the tick -------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        if self.lockstep:
            return self._ls.t_ns
        return int(self._now_clock.now().nanoseconds)

    def _tick(self) -> None:
        self._take_pending()
        now = self._now_ns()
        m = self._step(now)
        self._js_pub.publish(self._js_wire.payload(now, m.position, m.velocity, m.effort))
        self._watch(now)

    def _take_pending(self) -> None:
        """The newest command not read yet (if any) to the loop, as of its DDS reception time (now under /clock), with
        the publisher's sequence number (its gaps are the commands superseded; DDS's lost-sample event is not used)."""
        if self._cmd_reader is None:
            return
        got = self._cmd_reader.take()
        if got is None:
            return
        data, info = got
        arrival = info.get("received_timestamp")
        if self._now_clock.ros_time_is_active or not isinstance(arrival, int) or arrival <= 0:
            arrival = self._now_ns()
        self.loop.receive(data, arrival, info.get("publication_sequence_number"))

    def _check_sources(self) -> None:
        """Count the nodes publishing on the command input (see the module docstring) and tell the loop."""
        # counting endpoints is cheap, naming their nodes is not (3 ms at 20 Hz): named again only when the count
        # changed, while a fault stands, or while a name is not known yet (a restarted node's, for tens of ms)
        endpoints = self.count_publishers(self.command_topic)
        if endpoints == self._source_endpoints and not self.loop.foreign:
            return
        infos = self.get_publishers_info_by_topic(self.command_topic)
        named = all(i.node_name != UNKNOWN_NODE_NAME for i in infos)
        self._source_endpoints = endpoints if named else -1
        nodes = {(i.node_namespace, i.node_name) for i in infos}
        if len(nodes) == self.loop.command_sources:
            return
        self._take_pending()  # a command that came before this moment is handled as of its arrival
        self.loop.set_sources([topics.node_fqn(name, ns) for ns, name in nodes], self._now_ns())

    # -- diagnostics ------------------------------------------------------------------------------------
    def _diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        level, text, values = self.loop.status(time.monotonic())
        return _LEVELS[level], text, values

    def _on_diag_timer(self) -> None:
        if self.loop.t_ns is not None:
            self._publish_diag(self.loop.t_ns, "periodic")
        set_float_data(self._faults_msg, self.loop.input_faults.record())
        self._faults_pub.publish(self._faults_msg)

    def _publish_diag(self, t_ns: int, event: str) -> None:
        phase = self._phase
        values = self.loop.record(t_ns, event, None if phase is None else phase.skipped,
                                  0 if phase is None else phase.late)
        set_float_data(self._diag_msg, pack_record(self._diag_layout, values))
        self._diag_pub.publish(self._diag_msg)

    # -- lockstep ---------------------------------------------------------------------------------------
    def _setup_lockstep(self) -> None:
        """Lockstep: time is :class:`~smc_plant_sim.loop.Lockstep`'s step counter on /clock; the 1 kHz timer is off and
        the periodic diagnostics follow the counter (a timer on the sim clock fires when this node sees /clock)."""
        if self._phase is not None:
            self._phase.cancel()
        self._diag_timer.cancel()
        self._ls_stamp_offset: int | None = None
        self._clock_msg = ClockMsg()
        self._clock_pub = self.create_publisher(ClockMsg, CLOCK_TOPIC, qos.PUBLISH)
        # the controller's ~/state beside its ~/commands (the command input's sibling)
        state_topic = self.command_topic.rpartition("/")[0] + "/state"
        self.create_subscription(Float64MultiArray, topics.relative(topics.REFERENCE), self._ls_on_reference,
                                 qos.reference_read(True))
        self.create_subscription(Float64MultiArray, state_topic, self._ls_on_record, qos.LOCKSTEP_READ)
        self._ls_timer = self.create_timer(0.1, self._ls_wall_tick, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._ls_publish_clock()

    def _ls_publish_clock(self) -> None:
        self._clock_msg.clock.sec, self._clock_msg.clock.nanosec = divmod(self._ls.t_ns, 1_000_000_000)
        self._clock_pub.publish(self._clock_msg)

    def _ls_sample(self) -> None:
        """Publish the sample at the lockstep time and wait for its answer; /clock first when it is due."""
        if self._ls.clock_due():
            self._ls_publish_clock()
        self._tick()
        if self._ls.diag_due():
            self._on_diag_timer()
        self._ls.wait(self.loop.commands_accepted, time.monotonic())

    def _ls_advance(self) -> None:
        if self._ls.advance(self.loop.steps):
            self._ls_sample()

    def _ls_on_command(self, data: bytes) -> None:
        self.loop.receive(data, self._ls.t_ns)
        if self._ls.ready(self.loop.commands_accepted):
            self._ls_advance()

    def _ls_on_record(self, msg: Float64MultiArray) -> None:
        off = self._ls_stamp_offset
        if off is None:  # a fixed field: the same offset in every record
            off = self._ls_stamp_offset = next((int(d.stride) for d in msg.layout.dim if d.label == "stamp_s"), None)
            if off is None:
                return
        try:
            stamp = round(float(msg.data[off]) * 1.0e9)
        except (IndexError, ValueError, OverflowError):
            return
        if self._ls.answer(stamp) and self._ls.ready(self.loop.commands_accepted):
            self._ls_advance()

    def _ls_on_reference(self, msg: Float64MultiArray) -> None:
        if self._ls.start():
            self._ls_sample()

    def _ls_wall_tick(self) -> None:
        if self._ls.state != "running":
            self._ls_publish_clock()  # late joiners learn the time
        elif self._ls.overdue(time.monotonic()):
            self._ls_advance()

    def destroy_node(self) -> None:
        if self._cmd_reader is not None:
            self._cmd_reader.destroy()
            self._cmd_reader = None
        super().destroy_node()

    # -- parameters -------------------------------------------------------------------------------------
    def _build(self, values: dict[str, Any], changed: tuple[str, ...]) -> None:
        """Check a change once: the cross-field rules of the plant's parameter set (ParameterError refuses it)."""
        fields = {name: values[name] for name in changed if name in self._field_names}
        if fields:
            replace(self.loop.plant.params, **fields)

    def _apply(self, _built: None, values: dict[str, Any], changed: tuple[str, ...]) -> None:
        self._take_pending()  # a command that came before this change is handled as of its arrival
        loop = self.loop
        loop.advance_to(self._now_ns())  # a condition changes from now on, not from the previous tick
        for name in changed:
            if name in self._condition_names:
                loop.plant.set_condition(name, float(values[name]))
                self.get_logger().info(f"condition {name} = {values[name]!r}")
            elif name == "command_timeout_s":
                loop.command_timeout_s = float(values[name])
            elif name == "max_command_age_s":
                loop.max_command_age_s = float(values[name])
            elif name == "diagnostics_rate_hz":
                self.destroy_timer(self._diag_timer)
                self._diag_timer = self.create_timer(1.0 / float(values[name]), self._on_diag_timer)


def main(args: Sequence[str] | None = None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    sys.exit(main())
