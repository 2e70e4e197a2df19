"""The controller node (executable ``controller``): one law step per ``/joint_states`` sample.

The logic is :class:`smc_control.controller_loop.ControllerLoop` (the reference at the sample's stamp, the
period and its bound, the stamp rules and resets, the law step, clipping and conversion, the bumpless switch);
this node wires it to ROS. Each ``/joint_states`` sample's size is checked before it is deserialized
(``joint_states:oversized``, :func:`joint_state_max_bytes`), then its ``joints`` are selected by name, among any
others and in any order, as a ros2_control controller reads a joint_state_broadcaster's (a sample lacking one,
arrays of the wrong length or a non-finite position are refused: :class:`smc_msgs_py.conversions.JointSelector`)
and stepped. The command goes out on ``~/commands`` (``/controller/commands``; a plain ``Float64MultiArray``, one
value per input of the plant, that a ros2_control forward command controller takes as it is when remapped to its
``~/commands``) with the unit label of the plant's input, stamped with the sample it
answers (:class:`smc_msgs_py.wire.CommandWire`: the plant refuses one answering too old a sample);
``~/state`` (``/controller/state``) gets the step's record (:data:`smc_msgs_py.layouts.CONTROLLER_STATE_FIELDS`:
sliding variable, its derivative estimate, velocity estimate, reference, commands, saturation flags, then the
law's gains). A malformed reference preview is refused. Every refusal and reset is counted by reason on
``/controller/input_faults`` (:mod:`smc_msgs_py.faults`, 2 Hz) and logged at most once per reason every 5 s.

No preview yet means no command: the plant's watchdog holds its safe input until the reference is there.

Parameters (:mod:`smc_control.controller_schema`): ``plant``/``param_set`` (read-only: the nominal model and
limits come from this plant's parameter set), ``law`` (every registered law that imports), the shared settings
of :class:`~smc_control.laws.base.ControllerConfig` (``surface``, ``lambda_per_s``, ``output_mode``,
``diff_order``, ``diff_lipschitz``, ``transfer_tau_s``), ``output_limit`` (symmetric bound of the law's command in
its unit; 0 = the plant's own limits; a bound above them, i.e. beyond the supply, is refused), ``lock_safety``
(start-up only: :data:`SAFETY_PARAMETERS`, the law and its output bound, become read-only), the stamp rules
(``gap_reset_s``, ``stamp_tolerance_s``), ``joints`` and ``joint_state_max_joints`` (read-only), and the gains
of EVERY law under its name (``super_twisting.k1``, ``twisting.r1``, ...), so a law can be prepared before
switching to it. ``use_sim_time`` is fixed once the node runs (:class:`~smc_msgs_py.ros_params.ParameterHost`'s
``fixed_clock``: its stamp rules compare samples with its clock).

Changes while running (:class:`smc_msgs_py.ros_params.ParameterHost`): the on-set callback checks the new values
together with all the others and builds the resulting law once
(:func:`smc_control.controller_loop.law_for_change`: a surface the law cannot run on, a missing model, an output
mode the plant cannot take are refused with the reason; nothing changes if refused); the post-set callback
installs that law bumplessly (:meth:`~smc_control.controller_loop.ControllerLoop.switch`: the first command after
the switch equals the last one before it, the difference decays with ``transfer_tau_s``). A change of the stamp
rules alone builds no law.

A lifecycle node: with ``managed`` (read-only, false by default) it starts inactive and ``ros2 lifecycle set
/controller configure`` then ``activate`` start control, as ros2_control drives its controllers; ``deactivate``
stops the commands (the plant's watchdog applies its safe input) and a later ``activate`` starts again from a
reset law (counted as a reset). Without ``managed`` it configures and activates itself at start.
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from typing import Any

from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_control.controller_loop import (
    BACKWARD_RESET_SAMPLES,
    CONTROLLER_FAULTS,
    MAX_DT_FACTOR,
    ControllerLoop,
    law_for_change,
)
from smc_control.controller_schema import SAFETY_PARAMETERS, build_law, controller_parameter_specs
from smc_control.laws.base import Law
from smc_control.simulator import make_plant
from smc_msgs_py import qos, topics
from smc_msgs_py.conversions import JointSelector, JointStateError, make_record_msg, set_float_data
from smc_msgs_py.diagnostics import OK, WARN, DiagnosticsPublisher
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.node_util import run_node
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.param_specs import locked
from smc_msgs_py.preview import PreviewError, read_preview
from smc_msgs_py.ros_params import ParameterHost, declare_specs
from smc_msgs_py.schema import ParameterError
from smc_msgs_py.wire import CommandWire, FixedArrayWire

__all__ = ["BACKWARD_RESET_SAMPLES", "CONTROLLER_FAULTS", "MAX_DT_FACTOR", "ControllerNode", "main"]

JOINT_STATE_SLACK_BYTES = 1024
"""Room in the size bound of ``/joint_states`` for what is not joints (a frame_id, say)."""

JOINT_NAME_CHARS = 64
"""The name length the size bound allows every joint (ros2_control's names are tens of characters)."""


def joint_state_max_bytes(joint_names: Sequence[str], max_joints: int) -> int:
    """The longest ``/joint_states`` message (CDR bytes) the controller reads: longer ones are refused unread.

    What it must accept is any joint_state_broadcaster's sample naming ``joint_names`` among up to ``max_joints``
    joints (``joint_state_max_joints``): the bound is the size of such a sample with every joint named
    :data:`JOINT_NAME_CHARS` characters long (or the longest of ``joint_names``), velocity and effort filled, plus
    :data:`JOINT_STATE_SLACK_BYTES`. So a legitimate multi-joint sample is never refused, while a huge message (a
    flood of 10^5-joint ones took milliseconds each to deserialize) costs no deserialization."""
    n = max(int(max_joints), len(joint_names))
    name = "x" * max(JOINT_NAME_CHARS, *map(len, joint_names))
    zeros = [0.0] * n
    full = serialize_message(JointState(name=[name] * n, position=zeros, velocity=zeros, effort=zeros))
    return len(full) + JOINT_STATE_SLACK_BYTES


class ControllerNode(LifecycleNode):
    """``controller``: see the module docstring."""

    def __init__(self) -> None:
        super().__init__(topics.CONTROLLER_NODE)
        first, _ = controller_parameter_specs()
        # the plant, the surface and the nominal set fix the other parameters' defaults: declare them first
        early = declare_specs(self, {k: first[k] for k in ("plant", "surface", "param_set", "lock_safety",
                                                            "lockstep")})
        specs, self.laws = controller_parameter_specs(*(str(early[k]) for k in ("plant", "surface", "param_set")))
        if early["lock_safety"]:
            specs = locked(specs, SAFETY_PARAMETERS)
        if not self.laws:
            raise ParameterError("no control law could be imported")
        self.lockstep = bool(early["lockstep"])
        if self.lockstep:  # before the host, which fixes the clock from then on
            self.set_parameters([Parameter("use_sim_time", value=True)])
        self.params = ParameterHost(self, specs, self._build, self._apply, values=early, fixed_clock=True)
        values = self.params.values
        overrides = {"param_set": values["param_set"]} if values["param_set"] else {}
        self.plant = make_plant(str(values["plant"]), overrides)
        self.period_s = float(values["period_s"])
        clock = self.get_clock()
        self.input_faults = InputFaults(CONTROLLER_FAULTS, self.get_logger().warning,
                                        lambda: clock.now().nanoseconds * 1.0e-9)
        self.loop = ControllerLoop(self.plant, build_law(values, self.plant, self.laws, self.period_s),
                                   self.input_faults, period_s=self.period_s, lockstep=self.lockstep,
                                   gap_reset_s=values["gap_reset_s"], stamp_tolerance_s=values["stamp_tolerance_s"],
                                   now_ns=lambda: clock.now().nanoseconds)
        self._joints = JointSelector(values["joints"])
        self._set_state_wire()
        # stamped with the sample each command answers (layouts: the plant refuses one answering too old a sample)
        self._cmd_wire = CommandWire(self.plant.input_mode, self.loop.n_inputs)
        self._cmd_pub = self.create_publisher(Float64MultiArray, "~/commands", qos.publish_profile(self.lockstep))
        self._state_pub = self.create_publisher(Float64MultiArray, "~/state", qos.publish_profile(self.lockstep))
        self.create_subscription(Float64MultiArray, topics.relative(topics.REFERENCE), self._on_reference,
                                 qos.reference_read(self.lockstep))
        # raw: a sample's size is checked before it costs a deserialization (a 10^5-element JointState took
        # milliseconds, and a flood of them froze a composed bench's executor)
        self._js_max_bytes = joint_state_max_bytes(self._joints.joint_names, values["joint_state_max_joints"])
        self.create_subscription(JointState, topics.relative(topics.JOINT_STATES), self._on_state_bytes,
                                 qos.LOCKSTEP_READ if self.lockstep else qos.LOOP_READ, raw=True)
        self._faults_msg = make_record_msg(self.input_faults.layout)
        self._faults_pub = self.create_publisher(Float64MultiArray, "~/input_faults", qos.SLOW_PUBLISH)
        self._faults_timer = self.create_timer(0.5, self._publish_input_faults)
        self._diagnostics = DiagnosticsPublisher(self, self.plant.name, self._diagnostic_values)
        warn_unknown_overrides(self)
        self.get_logger().info(
            f"law {self.law.name} on {self.law.context.config.surface} for plant {self.plant.name} "
            f"({self.plant.input_mode}); laws offered: {', '.join(self.laws)}"
        )
        self._active = False
        self._activations = 0
        if values["managed"]:
            self.get_logger().info("managed: inactive until configured and activated (ros2 lifecycle set)")
        else:
            self.trigger_configure()
            self.trigger_activate()

    # -- lifecycle ------------------------------------------------------------------------------------------
    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self._activations:  # what the law held is from before the pause
            self.loop.reset("activated again")
        self._activations += 1
        self._active = True
        return TransitionCallbackReturn.SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._active = False
        self.get_logger().info("deactivated: no commands (the plant's watchdog applies its safe input)")
        return TransitionCallbackReturn.SUCCESS

    @property
    def law(self) -> Law:
        """The law in force."""
        return self.loop.law

    def _set_state_wire(self) -> None:
        """The state record's message for the loop's layout (it changes with the law's gains)."""
        loop = self.loop
        self._gain_names = loop.gain_names
        self._state_msg = make_record_msg(loop.state_layout)
        # the 1 kHz messages go out as CDR bytes built on a constant prefix (FixedArrayWire: same bytes, ~10x cheaper)
        self._state_wire = FixedArrayWire(self._state_msg, loop.state_layout.size)

    def _publish_input_faults(self) -> None:
        set_float_data(self._faults_msg, self.input_faults.record())
        self._faults_pub.publish(self._faults_msg)

    # -- callbacks ----------------------------------------------------------------------------------------
    def _on_reference(self, msg: Float64MultiArray) -> None:
        loop = self.loop
        try:
            preview = read_preview(msg)
        except (PreviewError, TypeError, ValueError, OverflowError) as err:
            loop.refuse_preview(str(err))
            return
        first = loop.preview is None
        if not loop.take_preview(preview):
            return
        if first:
            self.get_logger().info(f"reference received (origin {preview.origin_ns} ns): control starts")
        pending = loop.take_pending()
        if pending is not None:  # lockstep: the sample waiting for a preview that covers it
            self._on_state(pending)

    def _on_state_bytes(self, data: bytes) -> None:
        if not self._active:
            return
        if len(data) > self._js_max_bytes:
            self.input_faults.count("joint_states:oversized", f"joint state refused unread: {len(data)} bytes, more "
                                    f"than {self._js_max_bytes} (joint_state_max_joints)")
            return
        try:
            msg = deserialize_message(data, JointState)
        except Exception as err:  # malformed CDR: rclpy raises assorted types
            self.input_faults.count("joint_states:wrong_length", f"joint state refused: not a JointState ({err})")
            return
        self._on_state(msg)

    def _on_state(self, msg: JointState) -> None:
        loop = self.loop
        if loop.preview is None:
            loop.hold(msg)
            return
        try:
            t_ns, position = self._joints.parse(msg)
        except JointStateError as err:
            self.input_faults.count(f"joint_states:{err.reason}", f"joint state refused: {err}")
            return
        cmd = loop.step(t_ns, position, msg)
        if cmd is None:
            return
        self._cmd_pub.publish(self._cmd_wire.payload(t_ns, cmd))
        vals = loop.record()
        if loop.gain_names is not self._gain_names:
            self._set_state_wire()
        self._state_pub.publish(self._state_wire.payload(vals))

    def _diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """``/diagnostics`` (1 Hz): level, message and the values of the last second (steady clock)."""
        warn, text, values = self.loop.diagnostic_values()
        if not self._active:
            warn, text = True, "inactive (lifecycle): no commands sent"
        return (WARN if warn else OK), text, values

    # -- parameters -----------------------------------------------------------------------------------------
    def _build(self, values: dict[str, Any], changed: tuple[str, ...]) -> Law | None:
        return law_for_change(values, changed, self.plant, self.laws, self.period_s)

    def _apply(self, new: Law | None, values: dict[str, Any], changed: tuple[str, ...]) -> None:
        loop = self.loop
        loop.set_stamp_rules(values["gap_reset_s"], values["stamp_tolerance_s"])
        if new is None:  # the stamp rules alone
            return
        t_s = loop.switch(new)
        text = ", ".join(f"{name}={values[name]!r}" for name in changed)
        self.get_logger().info(f"switch {loop.switches} at t = {t_s:.4f} s: {text}; law {new.name} "
                               f"on {new.context.config.surface} (bumpless)")


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
