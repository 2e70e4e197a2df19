"""The controller node (executable ``controller``): one law step per ``/joint_states`` sample.

On each sample: the reference is the latest preview of ``/reference`` evaluated at the sample's stamp
(:meth:`smc_msgs_py.conversions.Preview.at`; experiment time t_s = stamp - origin), the period is the difference
of consecutive stamps (bounded by ``MAX_DT_FACTOR`` nominal periods; a repeated or older stamp is skipped), the
law steps (:meth:`smc_control.laws.base.Law.step`), its command is converted to the plant's input unit where the
law computes torque for a voltage plant (:func:`smc_control.simulator.command_converter`, the offline
simulator's own conversion), clipped to the plant's input limits, and published on ``~/commands``
(``/controller/commands``) with the unit label of the plant's input. ``~/state`` (``/controller/state``) gets
the step's record (:data:`smc_msgs_py.layouts.CONTROLLER_STATE_FIELDS`: sliding variable, its derivative
estimate, velocity estimate, reference, commands, saturation flags, then the law's gains).

No preview yet means no command: the plant's watchdog holds its safe input until the reference is there. A
step that fails (a malformed sample, a non-finite result) sends nothing and is logged (throttled): the watchdog
covers for it.

Input checks and resets (docs/safety.md): a ``/joint_states`` sample with other joint names, arrays of the wrong
length or a non-finite position is refused (:func:`smc_msgs_py.conversions.parse_joint_state`); one stamped
more than ``stamp_tolerance_s`` away from the node's clock is refused (future/past); a stamp at or before the
last one is skipped. A pause longer than ``gap_reset_s`` between two sample stamps (a plant restarted, the loop
broken) or between two samples on the node's steady clock (this process was stopped, e.g. SIGSTOP), or
``BACKWARD_RESET_SAMPLES`` stamps in a row going back (a new time base), resets the law (``law.reset()``: the
differentiators re-initialize from the next measurement, integrators and adaptive gains restart), so no stale
integrator survives the gap; after a pause of the node, samples queued in DDS during it are skipped
(``queued_in_pause``). Each command is stamped with the sample it answers (the layout's second dimension,
:class:`smc_msgs_py.conversions.CommandWire`): the plant refuses one answering too old a sample. A malformed
reference preview is refused. Every refusal and reset is counted by reason on ``/controller/input_faults``
(:mod:`smc_msgs_py.faults`, 2 Hz) and logged at most once per reason every 5 s.

Parameters: ``plant``/``param_set`` (read-only: the nominal model and limits come from this plant's parameter
set), ``law`` (every registered law that imports), the shared settings of
:class:`~smc_control.laws.base.ControllerConfig` (``surface``, ``lambda_per_s``, ``output_mode``,
``diff_order``, ``diff_lipschitz``, ``transfer_tau_s``), ``output_limit`` (symmetric bound of the law's command in
its unit; 0 = the plant's own limits; a bound above them, i.e. beyond the supply, is refused), ``lock_safety``
(start-up only: :data:`SAFETY_PARAMETERS`, the law and its output bound, become read-only), and the gains of
EVERY law under its name (``super_twisting.k1``, ``twisting.r1``, ...), so a law can be prepared before switching to it.

Changes while running: the on-set callback checks the new values together with all the others (types, ranges,
choices, and a trial construction of the resulting law: a surface the law cannot run on, a missing model, an
output mode the plant cannot take are refused with the reason); nothing changes if refused. The post-set
callback applies them bumplessly: a new law object is built (make_law) and warm-started from the last command
and the old law's differentiator states (``warm_start(last_command, old.export_estimates())``), so the first
command after the switch equals the last one before it and the difference decays with ``transfer_tau_s``.
When ``output_mode`` changes the command changes unit and only the differentiator states are handed over.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from smc_control.controller_schema import SAFETY_PARAMETERS, STAMP_RULES, build_law, controller_parameter_specs
from smc_control.laws import LAWS
from smc_control.laws.base import Law
from smc_control.simulator import command_converter, make_plant
from smc_msgs_py import qos, topics
from smc_msgs_py.conversions import (
    JOINT_STATE_FAULTS,
    JointStateError,
    make_record_msg,
    parse_joint_state,
    set_float_data,
)
from smc_msgs_py.diagnostics import OK, WARN, DiagnosticsPublisher
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.layouts import RecordLayout, controller_state_layout
from smc_msgs_py.node_util import run_node
from smc_msgs_py.param_check import warn_unknown_overrides
from smc_msgs_py.param_specs import changed_values, check_value, locked
from smc_msgs_py.preview import Preview, PreviewError, read_preview
from smc_msgs_py.ros_params import declare_specs, own_changes, validation_result
from smc_msgs_py.schema import ParameterError, fields_of, from_mapping
from smc_msgs_py.wire import CommandWire, FixedArrayWire

__all__ = ["BACKWARD_RESET_SAMPLES", "CONTROLLER_FAULTS", "MAX_DT_FACTOR", "ControllerNode", "main"]

JOINT_STATE_SLACK_BYTES = 1024
"""A ``/joint_states`` message longer than one of the plant's joints (names, three arrays) by more than this
(a frame_id, say) is refused unread (``joint_states:oversized``): its size is checked before it is deserialized."""


def joint_state_max_bytes(joint_names: Sequence[str]) -> int:
    """The longest ``/joint_states`` message (CDR bytes) the controller reads for these joints."""
    n = len(joint_names)
    zeros = [0.0] * n
    base = serialize_message(JointState(name=list(joint_names), position=zeros, velocity=zeros, effort=zeros))
    return len(base) + JOINT_STATE_SLACK_BYTES


MAX_DT_FACTOR = 3.0
"""The law's period is bounded to this many nominal periods: a pause of the loop (a stalled process) is not
integrated as one long step. The differentiator's discrete update (gains lambda_i L^((i+1)/(n+1)) dt) and the
integrators are tuned for the nominal period; one 20-37 ms step after a stall was seen to kick the EGR loop off
its hold. Longer pauses than ``gap_reset_s`` reset the law."""

BACKWARD_RESET_SAMPLES = 5
"""This many consecutive /joint_states stamps at or before the last one mean a new time base (a plant restarted
on a clock that went back): the law is reset and the new stamps are taken."""

CONTROLLER_FAULTS: tuple[str, ...] = (
    *(f"joint_states:{r}" for r in JOINT_STATE_FAULTS),
    "joint_states:stamp_future", "joint_states:stamp_past", "joint_states:stamp_not_increasing",
    "joint_states:gap_reset", "joint_states:queued_in_pause", "joint_states:oversized", "reference:malformed",
    "reference:wrong_joints",
    "steps:failed", "steps:non_finite_command",
)
"""Keys of ``/controller/input_faults`` (:mod:`smc_msgs_py.faults`); ``gap_reset`` counts law resets,
``queued_in_pause`` the samples skipped after a pause because they were taken before it ended."""


class ControllerNode(Node):
    """``controller``: see the module docstring."""

    def __init__(self) -> None:
        super().__init__(topics.CONTROLLER_NODE)
        first, _ = controller_parameter_specs()
        # the plant, the surface and the nominal set fix the other parameters' defaults: declare them first
        early = declare_specs(self, {k: first[k] for k in ("plant", "surface", "param_set", "lock_safety")})
        specs, self.laws = controller_parameter_specs(*(str(early[k]) for k in ("plant", "surface", "param_set")))
        if early["lock_safety"]:
            specs = locked(specs, SAFETY_PARAMETERS)
        if not self.laws:
            raise ParameterError("no control law could be imported")
        self._specs = specs
        self._values: dict[str, Any] = dict(early)
        self._values.update(declare_specs(self, {k: v for k, v in specs.items() if k not in early}))
        overrides = {"param_set": self._values["param_set"]} if self._values["param_set"] else {}
        self.plant = make_plant(str(self._values["plant"]), overrides)
        self.period_s = float(self._values["period_s"])
        self.max_dt_s = MAX_DT_FACTOR * self.period_s
        self.lockstep = bool(self._values["lockstep"])
        self._pending: JointState | None = None
        if self.lockstep:
            self.set_parameters([Parameter("use_sim_time", value=True)])
        self._set_stamp_rules(self._values)
        self.law_names = tuple(LAWS)
        self.n_inputs = len(self.plant.input_names)
        self.u_lo, self.u_hi = (float(x) for x in self.plant.input_limits)
        self._install(build_law(self._values, self.plant, self.laws, self.period_s), first=True)
        self.switches = 0

        self.preview: Preview | None = None
        self.previews_rejected = 0
        self._last_ns: int | None = None
        self._last_law_cmd: tuple[float, ...] | None = None
        self._gain_names: tuple[str, ...] = ()
        self._state_layout: RecordLayout = controller_state_layout(self.n_joints, self.n_inputs)
        self._state_msg = make_record_msg(self._state_layout)
        # the 1 kHz messages go out as CDR bytes built on a constant prefix (FixedArrayWire: same bytes, ~10x cheaper)
        self._state_wire = FixedArrayWire(self._state_msg, self._state_layout.size)
        # stamped with the sample each command answers (layouts: the plant refuses one answering too old a sample)
        self._cmd_wire = CommandWire(self.plant.input_mode, self.n_inputs)
        self._cmd_pub = self.create_publisher(Float64MultiArray, "~/commands", qos.publish_profile(self.lockstep))
        self._state_pub = self.create_publisher(Float64MultiArray, "~/state", qos.publish_profile(self.lockstep))
        self.create_subscription(Float64MultiArray, topics.relative(topics.REFERENCE), self._on_reference,
                                 qos.reference_read(self.lockstep))
        # raw: a sample's size is checked before it costs a deserialization (a 10^5-element JointState took
        # milliseconds, and a flood of them froze a composed bench's executor)
        self._js_max_bytes = joint_state_max_bytes(self.plant.joint_names)
        self.create_subscription(JointState, topics.relative(topics.JOINT_STATES), self._on_state_bytes,
                                 qos.LOCKSTEP_READ if self.lockstep else qos.LOOP_READ, raw=True)
        self._setup_input_checks()
        self.steps = 0
        self.steps_stale_reference = 0
        self._dg_prev = (time.monotonic(), 0, 0, 0)
        self._diagnostics = DiagnosticsPublisher(self, self.plant.name, self._diagnostic_values)
        warn_unknown_overrides(self)
        self.add_on_set_parameters_callback(self._validate)
        self.add_post_set_parameters_callback(self._apply)
        self.get_logger().info(
            f"law {self.law.name} on {self.law.context.config.surface} for plant {self.plant.name} "
            f"({self.plant.input_mode}); laws offered: {', '.join(self.laws)}"
        )

    def _install(self, law: Law, first: bool = False) -> None:
        self.law = law
        self.law_index = float(self.law_names.index(law.name))
        self.n_joints = law.context.n_joints
        self.joints = tuple(law.context.joints or ())
        self._convert = command_converter(self.plant, law)
        # the bound every command leaves with, in the law's unit (the plant's limits tightened by output_limit)
        self._law_lo, self._law_hi = float(law.context.u_min), float(law.context.u_max)

    # -- input checks and resets ---------------------------------------------------------------------------
    def _setup_input_checks(self) -> None:
        """Fault counters (published on /controller/input_faults at 2 Hz) and the stamp rules of _step_period."""
        self._node_clock = self.get_clock()
        self.input_faults = InputFaults(CONTROLLER_FAULTS, self.get_logger().warning,
                                        lambda: self._node_clock.now().nanoseconds * 1.0e-9)
        self._faults_msg = make_record_msg(self.input_faults.layout)
        self._faults_pub = self.create_publisher(Float64MultiArray, "~/input_faults", qos.SLOW_PUBLISH)
        self._faults_timer = self.create_timer(0.5, self._publish_input_faults)
        self._backward = 0
        self.resets = 0
        self._last_sample_mono_ns: int | None = None
        self._fresh_after_ns: int | None = None

    def _publish_input_faults(self) -> None:
        set_float_data(self._faults_msg, self.input_faults.record())
        self._faults_pub.publish(self._faults_msg)

    def _reset_state(self, why: str) -> None:
        """Forget the law's states (differentiators re-initialize from the next measurement, integrators at 0)."""
        self.law.reset()
        self._last_law_cmd = None
        self.resets += 1
        self.input_faults.count("joint_states:gap_reset", f"{why}: law reset ({self.resets} so far)")

    def _step_period(self, t_ns: int) -> float | None:
        """The law's period for a sample stamped ``t_ns``, or None to skip it (counted).

        Stamps further than ``stamp_tolerance_s`` from the node's clock are refused (future, past); a stamp at
        or before the last one is skipped, unless it is the BACKWARD_RESET_SAMPLES-th in a row (a new time
        base: reset); a pause longer than ``gap_reset_s`` resets the law (the plant restarted or the loop was
        broken: integrators and estimates of before the pause are stale); other periods are bounded by
        MAX_DT_FACTOR nominal periods. After a reset the law steps with the nominal period.

        The same pause measured on this node's steady clock between two samples (this process was stopped:
        SIGSTOP, swap, a debugger; or no sample came) resets the law too, and then the samples taken before the
        pause ended (stamped more than MAX_DT_FACTOR periods before the node's clock when the pause was seen:
        queued in DDS meanwhile) are skipped (``queued_in_pause``): the first command after a stall comes from a
        fresh law stepped on a fresh sample. Not in lockstep (sim time: a wall-clock pause ages nothing).
        """
        if not self.lockstep:  # lockstep: time is the plant's step counter, a wall-clock pause ages nothing
            mono = time.monotonic_ns()
            last_mono, self._last_sample_mono_ns = self._last_sample_mono_ns, mono
            pause_s = (mono - last_mono) * 1.0e-9 if last_mono is not None else 0.0
            if pause_s > self._gap_reset_s:
                # this process was stopped, or no sample came: what the law holds is from before the pause, and
                # the samples queued meanwhile (DDS buffers) are old; start afresh from one taken after it ended
                self._reset_state(f"pause of {pause_s:.3f} s between two samples on this node's steady clock "
                                  f"(gap_reset_s {self._gap_reset_s:g})")
                self._last_ns = None
                self._backward = 0
                self._fresh_after_ns = self._node_clock.now().nanoseconds - round(self.max_dt_s * 1.0e9)
        tol_ns = self._stamp_tol_ns
        if tol_ns > 0:
            now = self._node_clock.now().nanoseconds
            if t_ns - now > tol_ns:
                self.input_faults.count("joint_states:stamp_future", f"stamp {(t_ns - now) * 1e-9:.3f} s ahead")
                return None
            if now - t_ns > tol_ns:
                self.input_faults.count("joint_states:stamp_past", f"stamp {(now - t_ns) * 1e-9:.3f} s old")
                return None
        if self._fresh_after_ns is not None:
            if t_ns < self._fresh_after_ns:
                self.input_faults.count("joint_states:queued_in_pause",
                                        "sample taken before the end of a pause of this node: skipped")
                return None
            self._fresh_after_ns = None
        last = self._last_ns
        if last is None:
            self._last_ns = t_ns
            return self.period_s
        if t_ns <= last:
            self._backward += 1
            if self._backward < BACKWARD_RESET_SAMPLES:
                self.input_faults.count("joint_states:stamp_not_increasing",
                                        f"stamp {(last - t_ns) * 1e-9:.6f} s before the last one: skipped")
                return None
            self._backward = 0
            self._last_ns = t_ns
            self._reset_state(f"{BACKWARD_RESET_SAMPLES} stamps in a row at or before the last one")
            return self.period_s
        self._backward = 0
        self._last_ns = t_ns
        gap_s = (t_ns - last) * 1.0e-9
        if gap_s > self._gap_reset_s:
            self._reset_state(f"gap of {gap_s:.3f} s in /joint_states (gap_reset_s {self._gap_reset_s:g})")
            return self.period_s
        return min(gap_s, self.max_dt_s)

    # -- callbacks ----------------------------------------------------------------------------------------
    def _on_reference(self, msg: Float64MultiArray) -> None:
        try:
            preview = read_preview(msg)
        except (PreviewError, TypeError, ValueError, OverflowError) as err:
            self.previews_rejected += 1
            self.input_faults.count("reference:malformed", f"reference preview refused: {err}")
            return
        if preview.n_joints != self.n_joints:
            self.previews_rejected += 1
            self.input_faults.count(
                "reference:wrong_joints",
                f"reference preview for {preview.n_joints} joint(s) refused: the law controls {self.n_joints}")
            return
        if self.preview is None:
            self.get_logger().info(f"reference received (origin {preview.origin_ns} ns): control starts")
        self.preview = preview
        if self._pending is not None:  # lockstep: the sample waiting for a preview that covers it
            pending, self._pending = self._pending, None
            self._on_state(pending)

    def _on_state_bytes(self, data: bytes) -> None:
        if len(data) > self._js_max_bytes:
            self.input_faults.count("joint_states:oversized", f"joint state refused unread: {len(data)} bytes, more "
                                    f"than {self._js_max_bytes} for {len(self.plant.joint_names)} joint(s)")
            return
        try:
            msg = deserialize_message(data, JointState)
        except Exception as err:  # malformed CDR: rclpy raises assorted types
            self.input_faults.count("joint_states:wrong_length", f"joint state refused: not a JointState ({err})")
            return
        self._on_state(msg)

    def _on_state(self, msg: JointState) -> None:
        preview = self.preview
        if preview is None:
            if self.lockstep:
                self._pending = msg
            return
        try:
            t_ns, position = parse_joint_state(msg, self.plant.joint_names)
        except JointStateError as err:
            self.input_faults.count(f"joint_states:{err.reason}", f"joint state refused: {err}")
            return
        if self.lockstep and not preview.at((t_ns - preview.origin_ns) * 1.0e-9)[1]:
            self._pending = msg  # lockstep: answer it with the reference at its stamp, never a held one
            return
        dt = self._step_period(t_ns)
        if dt is None:
            return
        t_s = (t_ns - preview.origin_ns) * 1.0e-9
        ref, ok = preview.at(t_s)
        law = self.law
        try:
            out = law.step(t_s, position, ref, dt)
            lo, hi = self._law_lo, self._law_hi
            law_cmd = tuple(lo if c < lo else (hi if c > hi else c) for c in (float(c) for c in out.command))
            cmd = law_cmd if self._convert is None else tuple(float(c) for c in self._convert(law_cmd))
        except (ValueError, ArithmeticError, IndexError) as err:
            self.input_faults.count("steps:failed", f"law step failed at t = {t_s:.4f} s: {err}")
            return
        if not all(math.isfinite(c) for c in cmd):
            self.input_faults.count("steps:non_finite_command", f"non-finite command {cmd} at t = {t_s:.4f} s: "
                                    "not sent")
            return
        lo, hi = self.u_lo, self.u_hi
        cmd = tuple(lo if c < lo else (hi if c > hi else c) for c in cmd)
        self._cmd_pub.publish(self._cmd_wire.payload(t_ns, cmd))
        self._last_law_cmd = law_cmd
        self.steps += 1
        if not ok:
            self.steps_stale_reference += 1

        gains = out.gains
        if tuple(gains) != self._gain_names:
            self._gain_names = tuple(gains)
            self._state_layout = controller_state_layout(self.n_joints, self.n_inputs, self._gain_names)
            self._state_msg = make_record_msg(self._state_layout)
            self._state_wire = FixedArrayWire(self._state_msg, self._state_layout.size)
        # the record's data in the order of its layout (CONTROLLER_STATE_FIELDS, then the gains): one flat list,
        # no per-step dict (the wire checks the total count; each field has its J or M values by construction)
        vals = [t_ns * 1.0e-9, t_s, dt, self.law_index, self.switches, 1.0 if ok else 0.0]
        vals += [position[j] for j in self.joints]
        vals += [r[0] for r in ref]
        vals += [r[1] if len(r) > 1 else 0.0 for r in ref]
        vals += law.velocity_estimate()
        vals += out.sliding
        vals += out.sliding_rate
        vals += law_cmd
        vals += [1.0 if s else 0.0 for s in out.saturated]
        vals += cmd
        for v in gains.values():
            if isinstance(v, (int, float, np.floating, np.integer)):
                vals.append(v)
            else:
                vals += v
        self._state_pub.publish(self._state_wire.payload(vals))

    def _diagnostic_values(self) -> tuple[int, str, dict[str, Any]]:
        """``/diagnostics`` (1 Hz): level, message and the values of the last second (steady clock)."""
        t, steps, stale, faults = time.monotonic(), self.steps, self.steps_stale_reference, self.input_faults.total
        t0, steps0, stale0, faults0 = self._dg_prev
        self._dg_prev = (t, steps, stale, faults)
        rate = (steps - steps0) / (t - t0) if t > t0 else math.nan
        share = (stale - stale0) / (steps - steps0) if steps > steps0 else math.nan
        if self.preview is None:
            level, text = WARN, "waiting for the reference: no commands sent"
        elif steps == steps0:
            level, text = WARN, "no joint states: no commands sent"
        elif faults > faults0 or share > 0.0:
            level, text = WARN, f"{faults - faults0} input faults, {100.0 * share:.1f} % of steps on a held reference"
        else:
            level, text = OK, f"law {self.law.name} on {self.law.context.config.surface}"
        values: dict[str, Any] = {
            "rate_hz": rate, "stale_fraction": share, "law": self.law.name, "switches": self.switches,
            "resets": self.resets, "faults_total": faults, "previews_rejected": self.previews_rejected,
        }
        values.update({f"faults {k}": n for k, n in self.input_faults.counts.items() if n})
        return level, text, values

    # -- parameters -----------------------------------------------------------------------------------------
    def _candidate(self, params: Sequence[Parameter]) -> tuple[dict[str, Any], Law]:
        values = changed_values(self.get_name(), self._specs, self._values, {p.name: p.value for p in params})
        # the cross-field rules of every law whose gains change (twisting: r1 > r2 > 0), active or not
        for name in {p.name.partition(".")[0] for p in params if "." in p.name} & set(self.laws):
            gains = {f.name: values[f"{name}.{f.name}"] for f in fields_of(self.laws[name].params_type)}
            from_mapping(self.laws[name].params_type, gains)
        return values, build_law(values, self.plant, self.laws, self.period_s)

    def _validate(self, params: list[Parameter]) -> SetParametersResult:
        # the candidate built to validate the change is kept: _apply installs it instead of building it again
        self._kept: tuple[Any, dict[str, Any], Law] | None = None

        def check(ps: list[Parameter]) -> None:
            if ps:
                self._kept = (_change_key(ps), *self._candidate(ps))

        return validation_result(check, own_changes(self._specs, self._values, params))

    def _set_stamp_rules(self, values: dict[str, Any]) -> None:
        self._gap_reset_s = float(values["gap_reset_s"])
        # lockstep: the plant is the clock, and this node's view of /clock may lag its samples: no stamp check
        self._stamp_tol_ns = 0 if self.lockstep else round(float(values["stamp_tolerance_s"]) * 1.0e9)

    def _apply(self, params: list[Parameter]) -> None:
        params = own_changes(self._specs, self._values, params)
        if not params:
            return
        if all(p.name in STAMP_RULES for p in params):  # no new law for these
            values = dict(self._values)
            values.update({p.name: check_value(self._specs[p.name], p.value, p.name) for p in params})
            self._values = values
            self._set_stamp_rules(values)
            return
        kept, self._kept = getattr(self, "_kept", None), None
        values, new = kept[1:] if kept is not None and kept[0] == _change_key(params) else self._candidate(params)
        self._set_stamp_rules(values)
        old = self.law
        estimates = old.export_estimates()
        if self._last_law_cmd is not None and new.context.output_mode == old.context.output_mode:
            new.warm_start(self._last_law_cmd, estimates)
        elif self._last_law_cmd is not None:
            new.load_estimates(estimates)
        self._values = values
        self._install(new)
        self.switches += 1
        t_s = (self._last_ns - self.preview.origin_ns) * 1.0e-9 if self._last_ns and self.preview else float("nan")
        changed = ", ".join(f"{p.name}={p.value!r}" for p in params)
        self.get_logger().info(f"switch {self.switches} at t = {t_s:.4f} s: {changed}; law {new.name} "
                               f"on {new.context.config.surface} (bumpless)")


def _change_key(params: Sequence[Parameter]) -> tuple[tuple[str, str], ...]:
    """What identifies a parameter change (the names and values of the request)."""
    return tuple((p.name, repr(p.value)) for p in params)


def main(args: Sequence[str] | None = None) -> int:
    return run_node(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
