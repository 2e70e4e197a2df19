"""The plant simulator node (executable ``plant``).

Publishes ``/joint_states`` at ``rate_hz`` and applies the commands of ``/controller/commands``; a watchdog
applies the plant's safe input when commands stop. The physics is the plant object of
:mod:`smc_plant_sim.plants` (built by ``smc_control``-independent code: :func:`build_plant`); this module only
wires it to topics, parameters and the clock.

Time (a modelling choice): the plant runs in real time on the node's ROS clock. Each timer tick integrates the
plant from the previous tick's time to now with the input in force, and publishes the state stamped with now.
A command is applied from the moment it arrived (its DDS reception time): at each tick the plant takes the newest
command (:class:`smc_msgs_py.node_util.LatestReader`: no executor runs that subscription, so a flood on the input
costs the plant no Python work and cannot starve its timer; the ones never read are counted as superseded), is
first integrated up to its arrival time with the input held so far (so a transport delay acts on the physics
exactly as long as it lasts), then holds the new input. The offline simulator holds each command from its
sample's time instead; the difference between the two is what the transport does to timing. A gap longer than
``MAX_CATCH_UP_S`` (the process was suspended) is not integrated beyond that.

Lockstep (parameter ``lockstep``, read-only; docs/timing.md): the plant is the clock instead. It publishes
``/clock`` and uses sim time; it publishes the sample at t and advances exactly one period (with the answer's
command) only when the command and the controller's ``/controller/state`` record stamped t have both arrived;
after ``lockstep_steps`` periods it holds. The 1 kHz timer is off (see :meth:`PlantNode._setup_lockstep`).

Watchdog: at each tick, if no command was accepted for more than ``command_timeout_s`` (or none yet), the
plant's ``safe_input()`` is applied from that tick on (so the trip comes at most one period after the timeout),
a log line says so, and ``/plant/diagnostics`` gets an ``event`` record at once; the first accepted command
after that resumes control (another event). ``command_timeout_s`` is at most 1 s (a bench engineer's bound: the
EGR valve's spring needs about 0.5 s to close it). ``lock_safety`` (start-up only) makes the safety parameters
(:data:`SAFETY_PARAMETERS`) read-only for the experiment.

A step is "without a fresh command" when no command was accepted between the previous tick and this one; the
share is counted from the first accepted command on.

One experiment per plant: the plant counts the nodes publishing on its command input every
``SOURCE_CHECK_PERIOD_S`` (graph API; a node counts once, so a controller restarted under its name is not a second
source while its killed predecessor lingers in the graph). With more than one (a second controller, a
``ros2 topic pub`` beside the controller, another bench on the same names) it logs an error naming them,
publishes a ``foreign_source`` diagnostics event, applies its safe input and refuses every command (counted as
``commands:foreign_source``) until one is left; the next command then resumes control (the ``commands_resumed``
event), as after a watchdog trip.

Commands are refused (counted, never fatal) when the layout's unit label is not the plant's input unit, the
size is not the number of inputs, or a value is not finite (:func:`smc_msgs_py.conversions.parse_stamped_command`).
Fresh commands only: a command that names the sample it answers (the layout's ``stamp_ns=`` dimension, as the
project's controller sends it) is refused when that sample is older than ``max_command_age_s`` at the command's
arrival (``commands:stale``, never applied) or stamped after it (``commands:stamp_future``); a plain array has no
stamp and ages from its arrival (the watchdog bounds it).
A command beyond the input limits (the supply voltage, the torque limits) is clamped to them and applied. Both
are counted by reason on ``/plant/input_faults`` (:mod:`smc_msgs_py.faults`, published with each periodic
diagnostics record) and logged at most once per reason every 5 s (docs/safety.md).

Parameters: ``plant`` and ``param_set`` (read-only) choose the model; every field of the plant's parameter set
is a parameter with its schema's description and range. Fields that are run-time conditions of the plant
(``set_condition``: ``temperature_c``, ``load_torque_nm``, ...) can be changed while running; the others are
read-only after start (the plant precomputes from them). A condition the plant accepts but its parameter set
lacks (the SEA's ``load_torque_nm``) is declared as a node parameter of its own.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any, cast

from rcl_interfaces.msg import SetParametersResult
from rclpy.clock import Clock, ClockType, ROSClock
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_msgs_py import qos, topics
from smc_msgs_py.conversions import (
    COMMAND_FAULTS,
    CommandError,
    clamp_command,
    make_command_msg,
    make_record_msg,
    pack_record,
    parse_stamped_command,
    set_float_data,
)
from smc_msgs_py.diagnostics import ERROR, OK, WARN, DiagnosticsPublisher
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS, plant_diagnostics_layout
from smc_msgs_py.node_util import run_node
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.param_specs import changed_values, locked
from smc_msgs_py.ros_params import declare_specs, own_changes, validation_result
from smc_msgs_py.schema import replace
from smc_msgs_py.spinning import LatestReader, PhaseClock
from smc_msgs_py.wire import JointStateWire
from smc_plant_sim.plant_schema import NODE_SPECS, SAFETY_PARAMETERS, build_plant, plant_parameter_specs

__all__ = ["CLOCK_TOPIC", "LOCKSTEP_START_NS", "LOCKSTEP_TIMEOUT_S", "MAX_CATCH_UP_S", "PlantNode", "main"]

LOCKSTEP_START_NS = 1_000_000_000
"""Lockstep mode: the sim time (ns) of the first sample. Fixed, so that two runs stamp alike; not 0, because under
``use_sim_time`` a ROS time of 0 means "no /clock received yet"."""

LOCKSTEP_TIMEOUT_S = 2.0
"""Lockstep mode: wall time (s) the plant waits for the answer to a sample before it advances anyway with the
input in force (a controller that skipped a sample must not stall the run; counted in ``lockstep_timeouts``)."""

LOCKSTEP_FIRST_TIMEOUT_S = 30.0
"""Lockstep mode: the same wait for the first sample's answer. A controller started beside the plant may match it
and answer seconds later under load (transient local hands it the sample); with the 2 s wait, a run once began
with the safe input for its first period."""

CLOCK_TOPIC = "/clock"

FOREIGN_SOURCE = "foreign_source"
"""Input fault key (``commands:foreign_source``): a command refused because the input has several publishers."""

STALE = "stale"
"""Input fault key (``commands:stale``): a command answering a sample older than ``max_command_age_s``."""

STAMP_FUTURE = "stamp_future"
"""Input fault key (``commands:stamp_future``): a command answering a sample stamped after its own arrival."""

OVERSIZED = "oversized"
"""Input fault key (``commands:oversized``): a command longer than :func:`command_max_bytes`, refused unread."""

COMMAND_SLACK_BYTES = 1024
"""A command longer than the plant's own stamped command by more than this is refused before it is deserialized:
a 0.9 MB command of layout dimensions took 55 ms to deserialize (one tick of the plant, holding the GIL)."""


def command_max_bytes(input_mode: str, n_inputs: int) -> int:
    """The longest command (CDR bytes) the plant reads: its stamped command plus :data:`COMMAND_SLACK_BYTES`."""
    return len(serialize_message(make_command_msg(input_mode, n_inputs, 0))) + COMMAND_SLACK_BYTES


STALE_WARN_SHARE = 0.05
"""``/diagnostics`` warns when more than this share of the last second's steps had no fresh command."""

UNKNOWN_NODE_NAME = "_NODE_NAME_UNKNOWN_"
"""What the graph names a publisher whose node it has not learnt yet (rmw)."""

SOURCE_CHECK_PERIOD_S = 0.05
"""How often the plant counts the publishers on its command input (s, steady clock)."""

MAX_CATCH_UP_S = 1.0
"""Longest stretch of time one tick integrates (s); longer gaps are dropped, not simulated."""

class PlantNode(Node):
    """``plant``: one plant object stepped in real time; see the module docstring."""

    def __init__(self) -> None:
        super().__init__(topics.PLANT_NODE)
        head = declare_specs(self, {k: NODE_SPECS[k] for k in ("plant", "param_set", "lock_safety")})
        self.plant_name = str(head["plant"])
        self.param_set = str(head["param_set"])
        specs, self._field_names, self._condition_names = plant_parameter_specs(self.plant_name, self.param_set)
        if head["lock_safety"]:
            specs = locked(specs, SAFETY_PARAMETERS)
        rest = {k: v for k, v in specs.items() if k not in head}
        values = declare_specs(self, rest)
        self._specs = specs
        self._values: dict[str, Any] = {**head, **values}
        fields = {k: values[k] for k in self._field_names}
        self.plant = build_plant(self.plant_name, self.param_set, fields, seed=int(values["seed"]))
        for name in self._condition_names - self._field_names:
            self.plant.set_condition(name, float(values[name]))

        self.rate_hz = float(values["rate_hz"])
        self.period_s = 1.0 / self.rate_hz
        self.command_timeout_s = float(values["command_timeout_s"])
        self.max_command_age_s = float(values["max_command_age_s"])
        self.input_mode = self.plant.input_mode
        self.n_inputs = len(self.plant.input_names)
        self._safe = tuple(float(x) for x in self.plant.safe_input())
        self.lockstep = bool(values["lockstep"])
        self._ls_t_ns = LOCKSTEP_START_NS

        # state of the loop (times in ns on the node's ROS clock)
        self._now_clock = self.get_clock()
        self._ros_clock = cast(ROSClock, self._now_clock)
        self._t_ns: int | None = None
        self._t_first_ns: int | None = None
        self._u: tuple[float, ...] = self._safe
        self._u_cmd: tuple[float, ...] = self._safe
        self._last_cmd_ns: int | None = None
        self._fresh = False
        self.watchdog_active = True
        self.steps = 0
        self.steps_commanded = 0
        self.steps_stale = 0
        self.commands_accepted = 0
        self.commands_rejected = 0
        self.commands_stale = 0
        self.commands_superseded = 0
        self._last_seq: int | None = None
        self._window_max_age_ns = -1
        self.last_rejection = ""
        self._window_steps = 0
        self._window_t0_ns: int | None = None
        self._window_max_ns = 0
        self._last_tick_ns: int | None = None
        self._period_ns = round(1.0e9 / self.rate_hz)

        # /joint_states goes out as CDR bytes built on constant pieces (JointStateWire: same bytes, ~5x cheaper)
        self._js_wire = JointStateWire(self.plant.joint_names)
        self._diag_layout = plant_diagnostics_layout(self.n_inputs)
        self._diag_msg = make_record_msg(self._diag_layout)
        self._js_pub = self.create_publisher(JointState, topics.relative(topics.JOINT_STATES),
                                             qos.publish_profile(self.lockstep))
        self._diag_pub = self.create_publisher(Float64MultiArray, "~/diagnostics",
                                               qos.publish_profile(self.lockstep, slow=True))
        # real time: the newest command is taken at each tick, by the plant itself (LatestReader: no executor runs
        # the subscription, so a flood on the input costs no Python work); lockstep: every answer, as it comes
        self._cmd_reader: LatestReader | None = None
        if self.lockstep:
            self.command_topic = self.create_subscription(
                Float64MultiArray, str(values["command_topic"]), self._ls_on_command, qos.LOCKSTEP_READ,
                raw=True).topic_name
        else:
            self._cmd_reader = LatestReader(self, Float64MultiArray, str(values["command_topic"]), qos.LOOP_READ)
            self.command_topic = self._cmd_reader.topic_name
        self._setup_input_faults()
        self.command_sources = 0
        self._source_endpoints = 0
        self._foreign = False
        # the graph is watched on the steady clock (also in lockstep, where the node's clock is the step counter)
        self._sources_timer = self.create_timer(SOURCE_CHECK_PERIOD_S, self._check_sources,
                                                clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._dg_prev = (time.monotonic(), 0, 0, 0)
        self._diagnostics = DiagnosticsPublisher(self, self.plant_name, self._diagnostic_values)
        # real time: a clock that keeps its phase (late ticks caught up, node_util.PhaseClock); under an external
        # /clock (use_sim_time, not lockstep) an rclpy timer on the node's clock, which follows it
        self._phase: PhaseClock | None = None
        if self.get_parameter("use_sim_time").value and not self.lockstep:
            self._timer = self.create_timer(self.period_s, self._tick)
        else:
            self._phase = PhaseClock(self, self.period_s, self._tick)
        self._diag_timer = self.create_timer(1.0 / float(values["diagnostics_rate_hz"]), self._on_diag_timer)
        if self.lockstep:
            self._setup_lockstep(int(values["lockstep_steps"]), float(values["diagnostics_rate_hz"]),
                                 float(values["clock_period_s"]))
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        warn_unknown_overrides(self)
        unit = make_command_msg(self.input_mode, self.n_inputs).layout.dim[0].label
        self.get_logger().info(
            f"plant {self.plant_name} at {self.rate_hz:g} Hz; takes {self.input_mode} ({unit}) on "
            f"{self.command_topic}; watchdog {self.command_timeout_s:g} s; run-time conditions: "
            f"{', '.join(sorted(self._condition_names)) or 'none'}"
        )

    # -- time ---------------------------------------------------------------------------------------------
    def _now_ns(self) -> int:
        if self.lockstep:
            return self._ls_t_ns
        return int(self._now_clock.now().nanoseconds)

    def _advance_to(self, t_ns: int) -> None:
        """Integrate the plant from its time to ``t_ns`` with the input in force."""
        if self._t_ns is None:
            self._t_ns = t_ns
            return
        dt_s = (t_ns - self._t_ns) * 1.0e-9
        if dt_s <= 0.0:
            return
        dt_s = min(dt_s, MAX_CATCH_UP_S)
        max_step = 10.0 * self.period_s
        u = self._u
        while dt_s > max_step:
            self.plant.step(u, max_step)
            dt_s -= max_step
        self.plant.step(u, dt_s)
        self._t_ns = t_ns

    # -- callbacks ----------------------------------------------------------------------------------------
    def _tick(self) -> None:
        self._take_pending()
        now = self._now_ns()
        self._advance_to(now)
        if self._t_first_ns is None:
            self._t_first_ns = now
            self._window_t0_ns = now
        if self._last_tick_ns is not None:
            self._window_max_ns = max(self._window_max_ns, now - self._last_tick_ns)
        self._last_tick_ns = now
        self.steps += 1
        self._window_steps += 1
        if self._last_cmd_ns is not None:
            self.steps_commanded += 1
            if not self._fresh:
                self.steps_stale += 1
        self._fresh = False
        m = self.plant.measure()
        self._js_pub.publish(self._js_wire.payload(now, m.position, m.velocity, m.effort))
        # watchdog, decided at this tick for the next interval
        if not self.watchdog_active and self._last_cmd_ns is not None:
            age = (now - self._last_cmd_ns) * 1.0e-9
            if age > self.command_timeout_s:
                self.watchdog_active = True
                self._u = self._safe
                self.get_logger().warning(
                    f"watchdog: no command for {age * 1e3:.1f} ms (timeout {self.command_timeout_s * 1e3:g} ms); "
                    f"applying the safe input {self._safe}"
                )
                self._publish_diag(now, "watchdog_tripped")

    def ticks_missed(self, t_ns: int) -> int:
        """Periods of the plant's clock up to ``t_ns`` that had no tick. The plant's :class:`PhaseClock` catches a
        late tick up and skips only when it is more than ``MAX_CATCH_UP_PERIODS`` behind (the process was stopped);
        it counts what it skipped. Under an external clock (an rclpy timer, which skips every period it is a whole
        period late for): the elapsed periods since the first tick, less the ticks made. The plant integrates
        across a skipped period (nothing of the physics is lost) but publishes no sample for it."""
        if self._phase is not None:
            return self._phase.skipped
        if self._t_first_ns is None:
            return 0
        return max(0, (t_ns - self._t_first_ns) // self._period_ns + 1 - self.steps)

    def ticks_caught_up(self) -> int:
        """Ticks run a period or more after they were due (each as soon as possible after the one before)."""
        return self._phase.late if self._phase is not None else 0

    def _setup_input_faults(self) -> None:
        """Counters of refused/clamped commands (:mod:`smc_msgs_py.faults`), published on /plant/input_faults
        with every periodic diagnostics record; log lines at most one per reason every 5 s."""
        self._u_lo, self._u_hi = (float(x) for x in self.plant.input_limits)
        self.command_max_bytes = command_max_bytes(self.input_mode, self.n_inputs)
        self.input_faults = InputFaults([f"commands:{r}" for r in (*COMMAND_FAULTS, STALE, STAMP_FUTURE,
                                                                   FOREIGN_SOURCE, OVERSIZED)],
                                        self.get_logger().warning, lambda: self._now_ns() * 1.0e-9)
        self._faults_msg = make_record_msg(self.input_faults.layout)
        self._faults_pub = self.create_publisher(Float64MultiArray, "~/input_faults", qos.SLOW_PUBLISH)

    def _publish_input_faults(self) -> None:
        set_float_data(self._faults_msg, self.input_faults.record())
        self._faults_pub.publish(self._faults_msg)

    def _check_sources(self) -> None:
        """One experiment per plant: more than one node publishing on the command input is a fault. From the moment it
        is seen the safe input is applied and every command is refused (counted as ``foreign_source``) until
        one publisher is left; then the next accepted command resumes control, as after a watchdog trip."""
        # sources are nodes: a node restarted after a SIGKILL leaves its dead publisher in the graph until the DDS
        # lease expires (seconds); under the same full name it is the same source, not a second one
        # counting endpoints is cheap; naming their nodes is not (about 3 ms at 20 Hz in a composed bench): the
        # nodes are named again only when the count changed, while a fault stands, or while a name was not known
        # yet (a restarted node's endpoint shows as _NODE_NAME_UNKNOWN_ for tens of ms)
        endpoints = self.count_publishers(self.command_topic)
        if endpoints == self._source_endpoints and not self._foreign:
            return
        infos = self.get_publishers_info_by_topic(self.command_topic)
        named = all(i.node_name != UNKNOWN_NODE_NAME for i in infos)
        self._source_endpoints = endpoints if named else -1
        nodes = {(i.node_namespace, i.node_name) for i in infos}
        n = len(nodes)
        if n == self.command_sources:
            return
        self._take_pending()  # a command that came before this moment is handled as of its arrival
        self.command_sources = n
        if n > 1 and not self._foreign:
            self._foreign = True
            now = self._now_ns()
            self._advance_to(now)
            self._u = self._safe
            self.watchdog_active = True
            who = sorted(topics.node_fqn(name, ns) for ns, name in nodes)
            self.get_logger().error(
                f"{n} publishers on {self.command_topic} ({', '.join(who)}): a second command source is a fault; "
                f"applying the safe input {self._safe} until one is left")
            self._publish_diag(now, "foreign_source")
        elif n <= 1 and self._foreign:
            self._foreign = False
            self.get_logger().warning(f"{n} publisher(s) on {self.command_topic}: the next command resumes control")

    def _take_pending(self) -> None:
        """Take the newest command not read yet (if any) and handle it as of its arrival (its DDS reception time;
        the node's clock now when that is ROS time from /clock). Those its publisher sent in between were never
        read, and those that never arrived whole (a message too large for the transport), are counted as superseded
        (a gap in the publisher's sequence numbers; DDS's own lost-sample event is not used: LatestReader)."""
        if self._cmd_reader is None:
            return
        got = self._cmd_reader.take()
        if got is None:
            return
        data, info = got
        seq = info.get("publication_sequence_number")
        if isinstance(seq, int):
            if self._last_seq is not None and seq > self._last_seq + 1:
                self.commands_superseded += seq - self._last_seq - 1
            self._last_seq = seq
        arrival = info.get("received_timestamp")
        if self._ros_clock.ros_time_is_active or not isinstance(arrival, int) or arrival <= 0:
            arrival = self._now_ns()
        self._handle_command(data, arrival)

    def _handle_command(self, data: bytes, arrival_ns: int) -> None:
        """Check one command (layout, unit, length, finite values, the age of the sample it answers) and apply it
        from ``arrival_ns`` on, or refuse and count it (one longer than ``command_max_bytes``: unread)."""
        if len(data) > self.command_max_bytes:
            self.commands_rejected += 1
            self.last_rejection = f"{len(data)} bytes, more than {self.command_max_bytes}"
            self.input_faults.count(f"commands:{OVERSIZED}", f"command refused unread: {self.last_rejection}")
            return
        try:
            u, stamp = parse_stamped_command(deserialize_message(data, Float64MultiArray), self.input_mode,
                                             self.n_inputs)
        except (CommandError, TypeError, ValueError, OverflowError, RuntimeError) as err:
            self.commands_rejected += 1
            self.last_rejection = str(err)[:400]
            self.input_faults.count(f"commands:{getattr(err, 'reason', 'layout')}", f"command refused: {err}")
            return
        age_ns = 0 if stamp is None else arrival_ns - stamp
        if age_ns < 0:
            self.commands_rejected += 1
            self.input_faults.count(f"commands:{STAMP_FUTURE}", f"command refused: it answers a sample stamped "
                                    f"{-age_ns * 1e-9:.6f} s after its arrival")
            return
        if age_ns * 1.0e-9 > self.max_command_age_s:
            self.commands_stale += 1
            self.input_faults.count(f"commands:{STALE}", f"command refused: it answers a sample {age_ns * 1e-9:.4f} "
                                    f"s old (max_command_age_s {self.max_command_age_s:g})")
            return
        u, clamped = clamp_command(u, self._u_lo, self._u_hi)
        if clamped:
            self.input_faults.count("commands:beyond_limit",
                                    f"command beyond the input limits [{self._u_lo:g}, {self._u_hi:g}]: clamped")
        if self._foreign:  # counted by reason (input faults), not with the malformed ones
            self.input_faults.count(f"commands:{FOREIGN_SOURCE}",
                                    f"command refused: {self.command_sources} publishers on {self.command_topic}")
            return
        self._advance_to(arrival_ns)
        self._u_cmd = u
        self._last_cmd_ns = arrival_ns
        self._fresh = True
        self.commands_accepted += 1
        self._window_max_age_ns = max(self._window_max_age_ns, age_ns)
        self._u = u
        if self.watchdog_active:
            self.watchdog_active = False
            first = self.commands_accepted == 1
            self.get_logger().info("commands received: control starts" if first else
                                   "commands resumed: watchdog released")
            self._publish_diag(arrival_ns, "commands_resumed")

    def _diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """``/diagnostics`` (1 Hz): level, message and the values of the last second (steady clock)."""
        t, steps, stale, commanded = time.monotonic(), self.steps, self.steps_stale, self.steps_commanded
        t0, steps0, stale0, commanded0 = self._dg_prev
        self._dg_prev = (t, steps, stale, commanded)
        rate = (steps - steps0) / (t - t0) if t > t0 else math.nan
        share = (stale - stale0) / (commanded - commanded0) if commanded > commanded0 else math.nan
        if self._foreign:
            level, text = ERROR, f"{self.command_sources} command sources: safe input applied"
        elif self.watchdog_active:
            level, text = WARN, ("waiting for commands: safe input applied" if self._last_cmd_ns is None else
                                 "watchdog tripped: no commands, safe input applied")
        elif share > STALE_WARN_SHARE:
            level, text = WARN, f"{100.0 * share:.1f} % of steps without a fresh command"
        else:
            level, text = OK, "commands applied"
        values: dict[str, Any] = {
            "rate_hz": rate, "nominal_rate_hz": self.rate_hz, "stale_fraction": share,
            "watchdog": "tripped" if self.watchdog_active else "released",
            "command_timeout_s": self.command_timeout_s, "command_topic": self.command_topic,
            "command_sources": self.command_sources, "commands_accepted": self.commands_accepted,
            "commands_rejected": self.commands_rejected, "commands_stale": self.commands_stale,
            "commands_superseded": self.commands_superseded, "max_command_age_s": self.max_command_age_s,
            "faults_total": self.input_faults.total,
            "applied_input": self._u,
        }
        values.update({f"faults {k}": n for k, n in self.input_faults.counts.items() if n})
        return level, text, values

    def _on_diag_timer(self) -> None:
        if self._t_ns is not None:
            self._publish_diag(self._t_ns, "periodic")
        self._publish_input_faults()

    def _publish_diag(self, t_ns: int, event: str) -> None:
        nan = math.nan
        age = (t_ns - self._last_cmd_ns) * 1.0e-9 if self._last_cmd_ns is not None else nan
        elapsed = (t_ns - self._t_first_ns) * 1.0e-9 if self._t_first_ns is not None else 0.0
        mean_rate = (self.steps - 1) / elapsed if elapsed > 0.0 else nan
        values: dict[str, Any] = {
            "stamp_s": t_ns * 1.0e-9,
            "event": DIAGNOSTIC_EVENTS[event],
            "watchdog_active": 1.0 if self.watchdog_active else 0.0,
            "command_age_s": age,
            "command_timeout_s": self.command_timeout_s,
            "steps": self.steps,
            "steps_commanded": self.steps_commanded,
            "steps_without_fresh_command": self.steps_stale,
            "share_without_fresh_command": (self.steps_stale / self.steps_commanded if self.steps_commanded
                                            else nan),
            "commands_accepted": self.commands_accepted,
            "commands_rejected": self.commands_rejected,
            "commands_stale": self.commands_stale,
            "commands_superseded": self.commands_superseded,
            "max_command_age_s": self.max_command_age_s,
            "mean_rate_hz": mean_rate,
            "ticks_missed": self.ticks_missed(t_ns),
            "ticks_caught_up": self.ticks_caught_up(),
            "applied_input": self._u,
            "command_sources": float(self.command_sources),
        }
        if event == "periodic":
            window = (t_ns - self._window_t0_ns) * 1.0e-9 if self._window_t0_ns is not None else 0.0
            values["window_rate_hz"] = self._window_steps / window if window > 0.0 else nan
            values["window_max_period_s"] = self._window_max_ns * 1.0e-9
            values["window_max_command_age_s"] = self._window_max_age_ns * 1.0e-9 if self._window_max_age_ns >= 0 \
                else nan
            self._window_max_age_ns = -1
            self._window_steps = 0
            self._window_t0_ns = t_ns
            self._window_max_ns = 0
        set_float_data(self._diag_msg, pack_record(self._diag_layout, values))
        self._diag_pub.publish(self._diag_msg)

    # -- lockstep --------------------------------------------------------------------------------------------
    def _setup_lockstep(self, steps: int, diag_rate_hz: float, clock_period_s: float) -> None:
        """Lockstep mode: time is a step counter published on /clock; see docs/timing.md.

        States: ``armed`` (/clock = LOCKSTEP_START_NS re-published every 0.1 s of wall time, no sample yet) until
        the first reference preview arrives (the origin is fixed and the recorder subscribed: ``smc run`` gives the
        origin only then); ``running``: the sample at t is published, and the plant advances to t + period only when
        both the answer's command (accepted by :meth:`_on_command`) and the controller's record stamped t
        (``/controller/state`` ``stamp_s``) have arrived; ``done`` after ``steps`` periods (0 = never): the plant
        holds, so the bag's content does not depend on when the nodes are stopped. The 1 kHz timer is off; the
        periodic diagnostics are published every ``1/diagnostics_rate_hz`` of sim time from the step counter (a
        timer on the node's sim clock would fire when this node happens to see /clock).
        """
        self.set_parameters([Parameter("use_sim_time", value=True)])
        if self._phase is not None:
            self._phase.cancel()
        self._diag_timer.cancel()
        self._ls_period_ns = round(1.0e9 / self.rate_hz)
        self._ls_diag_ns = max(self._ls_period_ns, round(1.0e9 / diag_rate_hz))
        # /clock every clock_period_s of sim time, on the period grid: every node's TimeSource takes each one (a
        # Python callback per node), which cost about a quarter of a composed lockstep bench's time at every step
        self._ls_clock_ns = max(1, round(clock_period_s * 1.0e9) // self._ls_period_ns) * self._ls_period_ns
        self._ls_steps_left = steps if steps > 0 else -1
        self.lockstep_state = "armed"
        self.lockstep_timeouts = 0
        self._ls_accepted0 = 0
        self._ls_answered = False
        self._ls_any_answer = False
        self._ls_stamp_offset: int | None = None
        self._ls_wait_t0 = 0.0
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
        sec, nanosec = divmod(self._ls_t_ns, 1_000_000_000)
        self._clock_msg.clock.sec = sec
        self._clock_msg.clock.nanosec = nanosec
        self._clock_pub.publish(self._clock_msg)

    def _ls_sample(self) -> None:
        """Publish the sample at the lockstep time and wait for its answer; /clock first when it is due."""
        if (self._ls_t_ns - LOCKSTEP_START_NS) % self._ls_clock_ns == 0 or self._ls_steps_left == 0:
            self._ls_publish_clock()
        self._tick()
        if self._ls_t_ns > LOCKSTEP_START_NS and (self._ls_t_ns - LOCKSTEP_START_NS) % self._ls_diag_ns == 0:
            self._on_diag_timer()
        self._ls_accepted0 = self.commands_accepted
        self._ls_answered = False
        self._ls_wait_t0 = time.monotonic()

    def _ls_advance(self) -> None:
        if self._ls_steps_left == 0:
            if self.lockstep_state != "done":
                self.lockstep_state = "done"
                self.get_logger().info(f"lockstep: {self.steps - 1} periods done at {self._ls_t_ns} ns; holding")
            return
        self._ls_steps_left -= 1
        self._ls_t_ns += self._ls_period_ns
        self._ls_sample()

    def _ls_try_advance(self) -> None:
        if self.lockstep_state == "running" and self._ls_answered and self.commands_accepted > self._ls_accepted0:
            self._ls_any_answer = True
            self._ls_advance()

    def _ls_on_command(self, data: bytes) -> None:
        self._handle_command(data, self._now_ns())
        self._ls_try_advance()

    def _ls_on_record(self, msg: Float64MultiArray) -> None:
        off = self._ls_stamp_offset
        if off is None:
            for dim in msg.layout.dim:
                if dim.label == "stamp_s":
                    off = self._ls_stamp_offset = int(dim.stride)  # a fixed field: same offset in every record
                    break
            else:
                return
        try:
            stamp = round(float(msg.data[off]) * 1.0e9)
        except (IndexError, ValueError, OverflowError):
            return
        if 2 * abs(stamp - self._ls_t_ns) < self._ls_period_ns:
            self._ls_answered = True
            self._ls_try_advance()

    def _ls_on_reference(self, msg: Float64MultiArray) -> None:
        if self.lockstep_state == "armed":
            self.lockstep_state = "running"
            self.get_logger().info(f"lockstep: reference seen, first sample at {self._ls_t_ns} ns (sim time)")
            self._ls_sample()

    def _ls_wall_tick(self) -> None:
        if self.lockstep_state != "running":
            self._ls_publish_clock()  # late joiners learn the time
        elif time.monotonic() - self._ls_wait_t0 > (limit := LOCKSTEP_TIMEOUT_S if self._ls_any_answer
                                                     else LOCKSTEP_FIRST_TIMEOUT_S):
            self.lockstep_timeouts += 1
            self.get_logger().warning(f"lockstep: no answer to the sample at {self._ls_t_ns} ns within "
                                      f"{limit:g} s; advancing with the input in force "
                                      f"({self.lockstep_timeouts} so far)")
            self._ls_advance()

    def destroy_node(self) -> None:
        if self._cmd_reader is not None:
            self._cmd_reader.destroy()
            self._cmd_reader = None
        super().destroy_node()

    # -- parameters -----------------------------------------------------------------------------------------
    def _candidate(self, params: Sequence[Parameter]) -> dict[str, Any]:
        """The full set of values after ``params``, every one checked; ParameterError otherwise."""
        values = changed_values(self.get_name(), self._specs, self._values, {p.name: p.value for p in params})
        changed_fields = {p.name: values[p.name] for p in params if p.name in self._field_names}
        if changed_fields:
            replace(self.plant.params, **changed_fields)  # cross-field rules of the parameter set
        return values

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        return validation_result(self._candidate, own_changes(self._specs, self._values, params))

    def _apply(self, params: list[Parameter]) -> None:
        params = own_changes(self._specs, self._values, params)
        if not params:
            return
        values = self._candidate(params)
        self._take_pending()  # a command that came before this change is handled as of its arrival
        now = self._now_ns()
        self._advance_to(now)  # a condition changes from now on, not from the previous tick
        for p in params:
            name = p.name
            if name in self._condition_names:
                self.plant.set_condition(name, float(values[name]))
                self.get_logger().info(f"condition {name} = {values[name]!r}")
            elif name == "command_timeout_s":
                self.command_timeout_s = float(values[name])
            elif name == "max_command_age_s":
                self.max_command_age_s = float(values[name])
            elif name == "diagnostics_rate_hz":
                self.destroy_timer(self._diag_timer)
                self._diag_timer = self.create_timer(1.0 / float(values[name]), self._on_diag_timer)
        self._values = values


def main(args: Sequence[str] | None = None) -> int:
    return run_node(PlantNode, args)


if __name__ == "__main__":
    sys.exit(main())
