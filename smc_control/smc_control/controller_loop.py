"""The controller's per-sample logic, without ROS: one law step per measured sample, and the rules around it.

:class:`ControllerLoop` is what the controller node (:mod:`smc_control.nodes.controller_node`) runs on each
``/joint_states`` sample, in plain values: a stamp in ns, the joints' positions, the latest reference preview
(:class:`smc_msgs_py.preview.Preview`). It answers with the command tuple to send (or None: nothing is
sent) and, after it, the values of the state record. The node only wires it to topics, timers and parameters.

On each sample: the reference is the preview evaluated at the sample's stamp (experiment time t_s = stamp -
origin), the period is the difference of consecutive stamps (bounded by :data:`MAX_DT_FACTOR` nominal periods),
the law steps, its command is clipped to the law's bound (the plant's limits tightened by ``output_limit``),
converted to the plant's input unit where the law computes torque for a voltage plant
(:func:`smc_control.simulator.command_converter`) and clipped to the plant's input limits. A non-finite command
or a failed step sends nothing (the plant's watchdog covers for it).

Stamp rules and resets (docs/safety.md): a sample stamped more than ``stamp_tolerance_s`` away from the node's
clock is refused (future/past); a stamp at or before the last one is skipped. A pause longer than
``gap_reset_s`` between two sample stamps (a plant restarted, the loop broken) or between two samples on the
steady clock (this process was stopped, e.g. SIGSTOP), or :data:`BACKWARD_RESET_SAMPLES` stamps in a row going
back (a new time base), resets the law (``law.reset()``: differentiators re-initialize from the next
measurement, integrators and adaptive gains restart); after a pause of the node, samples queued during it are
skipped (``queued_in_pause``). Every refusal and reset is counted by reason (:data:`CONTROLLER_FAULTS`) in the
node's :class:`smc_msgs_py.faults.InputFaults`.

Lockstep (sim time, deterministic): no stamp check and no steady-clock pause; a sample the preview does not
cover yet waits (:attr:`ControllerLoop.pending`) and is answered when a preview covering it arrives, never with
a held reference.

A law switch (:meth:`ControllerLoop.switch`) is bumpless: the new law is warm-started from the last command
and the old law's differentiator states, so the first command after the switch equals the last one before it;
when the output mode changes (the command changes unit) only the differentiator states are handed over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from operator import itemgetter
from typing import TYPE_CHECKING, Any

import numpy as np

from smc_control.controller_schema import STAMP_RULES, build_law
from smc_control.laws import LAWS
from smc_control.laws.base import Law
from smc_control.simulator import command_converter
from smc_msgs_py.conversions import JOINT_STATE_FAULTS
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.layouts import RecordLayout, controller_state_layout
from smc_msgs_py.schema import fields_of, from_mapping
from smc_plant_sim.plants.base import Plant

if TYPE_CHECKING:
    from smc_msgs_py.preview import Preview

__all__ = ["BACKWARD_RESET_SAMPLES", "CONTROLLER_FAULTS", "MAX_DT_FACTOR", "ControllerLoop", "law_for_change"]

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


def law_for_change(values: dict[str, Any], changed: Sequence[str], plant: Plant, laws: dict[str, Any],
                   period_s: float) -> Law | None:
    """The law a parameter change makes (built once), or None when only the stamp rules change.

    ``values`` are all the node's values after the change. The cross-field rules of every other law whose gains
    change (twisting: r1 > r2 > 0) are checked too, so a law prepared before a switch to it is valid.
    :class:`smc_msgs_py.schema.ParameterError` names what is refused."""
    if all(name in STAMP_RULES for name in changed):
        return None
    active = str(values["law"])
    for name in {n.partition(".")[0] for n in changed if "." in n} & set(laws) - {active}:
        from_mapping(laws[name].params_type, {f.name: values[f"{name}.{f.name}"]
                                              for f in fields_of(laws[name].params_type)})
    return build_law(values, plant, laws, period_s)


_first = itemgetter(0)


class ControllerLoop:
    """One law step per sample, with the stamp, reset and reference rules (see the module docstring).

    ``now_ns()`` is the node's clock (ns: ROS time, sim time in lockstep), ``mono_ns()`` a steady clock (ns);
    ``faults`` counts and logs what is refused (keys :data:`CONTROLLER_FAULTS`).
    """

    def __init__(self, plant: Plant, law: Law, faults: InputFaults, *, period_s: float, lockstep: bool,
                 gap_reset_s: float, stamp_tolerance_s: float, now_ns: Callable[[], int],
                 mono_ns: Callable[[], int] = time.monotonic_ns, law_names: Sequence[str] | None = None) -> None:
        self.plant = plant
        self.faults = faults
        self.period_s = float(period_s)
        self.max_dt_s = MAX_DT_FACTOR * self.period_s
        self.lockstep = bool(lockstep)
        self.law_names = tuple(LAWS if law_names is None else law_names)  # the registry as it is now
        self.n_inputs = len(plant.input_names)
        self.u_lo, self.u_hi = (float(x) for x in plant.input_limits)
        self._now_ns = now_ns
        self._mono_ns = mono_ns
        self.set_stamp_rules(gap_reset_s, stamp_tolerance_s)
        self._install(law)
        self.preview: Preview | None = None
        self.pending: Any = None
        """Lockstep: the sample waiting for a preview that covers it (whatever the caller passed with it)."""
        self.steps = 0
        self.steps_stale_reference = 0
        self.resets = 0
        self.switches = 0
        self.previews_rejected = 0
        self.gain_names: tuple[str, ...] = ()
        self.state_layout: RecordLayout = controller_state_layout(self.n_joints, self.n_inputs)
        self._last_ns: int | None = None
        self._last_law_cmd: tuple[float, ...] | None = None
        self._backward = 0
        self._last_sample_mono_ns: int | None = None
        self._fresh_after_ns: int | None = None
        self._step: tuple[Any, ...] | None = None
        self._dg_prev = (self._mono_ns() * 1.0e-9, 0, 0, 0)

    def _install(self, law: Law) -> None:
        self.law = law
        self.law_index = float(self.law_names.index(law.name))
        self.n_joints = law.context.n_joints
        self.joints = tuple(law.context.joints or ())
        self._convert = command_converter(self.plant, law)
        # the bound every command leaves with, in the law's unit (the plant's limits tightened by output_limit)
        self._law_lo, self._law_hi = float(law.context.u_min), float(law.context.u_max)

    def set_stamp_rules(self, gap_reset_s: float, stamp_tolerance_s: float) -> None:
        self.gap_reset_s = float(gap_reset_s)
        # lockstep: the plant is the clock, and the node's view of /clock may lag its samples: no stamp check
        self._stamp_tol_ns = 0 if self.lockstep else round(float(stamp_tolerance_s) * 1.0e9)

    # -- reference -----------------------------------------------------------------------------------------
    def refuse_preview(self, text: str) -> None:
        """Count a reference message that is not a preview."""
        self.previews_rejected += 1
        self.faults.count("reference:malformed", f"reference preview refused: {text}")

    def take_preview(self, preview: Preview) -> bool:
        """Use ``preview`` from now on; False (counted) if it is for another number of joints."""
        if preview.n_joints != self.n_joints:
            self.previews_rejected += 1
            self.faults.count(
                "reference:wrong_joints",
                f"reference preview for {preview.n_joints} joint(s) refused: the law controls {self.n_joints}")
            return False
        self.preview = preview
        return True

    def hold(self, sample: Any) -> None:
        """A sample that came before any preview: lockstep keeps it for the first preview, else it is dropped."""
        if self.lockstep:
            self.pending = sample

    def take_pending(self) -> Any:
        """The sample kept for a preview (None if none), handed back once."""
        pending, self.pending = self.pending, None
        return pending

    # -- stamp rules ---------------------------------------------------------------------------------------
    def reset(self, why: str) -> None:
        """Forget the law's states (differentiators re-initialize from the next measurement, integrators at 0)."""
        self.law.reset()
        self._last_law_cmd = None
        self.resets += 1
        self.faults.count("joint_states:gap_reset", f"{why}: law reset ({self.resets} so far)")

    def step_period(self, t_ns: int) -> float | None:
        """The law's period for a sample stamped ``t_ns``, or None to skip it (counted).

        Stamps further than ``stamp_tolerance_s`` from the node's clock are refused (future, past); a stamp at
        or before the last one is skipped, unless it is the BACKWARD_RESET_SAMPLES-th in a row (a new time
        base: reset); a pause longer than ``gap_reset_s`` resets the law (the plant restarted or the loop was
        broken: integrators and estimates of before the pause are stale); other periods are bounded by
        MAX_DT_FACTOR nominal periods. After a reset the law steps with the nominal period.

        The same pause measured on the steady clock between two samples (this process was stopped: SIGSTOP,
        swap, a debugger; or no sample came) resets the law too, and then the samples taken before the pause
        ended (stamped more than MAX_DT_FACTOR periods before the node's clock when the pause was seen: queued
        in DDS meanwhile) are skipped (``queued_in_pause``): the first command after a stall comes from a fresh
        law stepped on a fresh sample. Not in lockstep (sim time: a wall-clock pause ages nothing).
        """
        if not self.lockstep:
            mono = self._mono_ns()
            last_mono, self._last_sample_mono_ns = self._last_sample_mono_ns, mono
            pause_s = (mono - last_mono) * 1.0e-9 if last_mono is not None else 0.0
            if pause_s > self.gap_reset_s:
                # this process was stopped, or no sample came: what the law holds is from before the pause, and
                # the samples queued meanwhile (DDS buffers) are old; start afresh from one taken after it ended
                self.reset(f"pause of {pause_s:.3f} s between two samples on this node's steady clock "
                           f"(gap_reset_s {self.gap_reset_s:g})")
                self._last_ns = None
                self._backward = 0
                self._fresh_after_ns = self._now_ns() - round(self.max_dt_s * 1.0e9)
        tol_ns = self._stamp_tol_ns
        if tol_ns > 0:
            now = self._now_ns()
            if t_ns - now > tol_ns:
                self.faults.count("joint_states:stamp_future", f"stamp {(t_ns - now) * 1e-9:.3f} s ahead")
                return None
            if now - t_ns > tol_ns:
                self.faults.count("joint_states:stamp_past", f"stamp {(now - t_ns) * 1e-9:.3f} s old")
                return None
        if self._fresh_after_ns is not None:
            if t_ns < self._fresh_after_ns:
                self.faults.count("joint_states:queued_in_pause",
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
                self.faults.count("joint_states:stamp_not_increasing",
                                  f"stamp {(last - t_ns) * 1e-9:.6f} s before the last one: skipped")
                return None
            self._backward = 0
            self._last_ns = t_ns
            self.reset(f"{BACKWARD_RESET_SAMPLES} stamps in a row at or before the last one")
            return self.period_s
        self._backward = 0
        self._last_ns = t_ns
        gap_s = (t_ns - last) * 1.0e-9
        if gap_s > self.gap_reset_s:
            self.reset(f"gap of {gap_s:.3f} s in /joint_states (gap_reset_s {self.gap_reset_s:g})")
            return self.period_s
        return min(gap_s, self.max_dt_s)

    # -- the step ------------------------------------------------------------------------------------------
    def step(self, t_ns: int, position: tuple[float, ...], sample: Any = None) -> tuple[float, ...] | None:
        """The command (plant's unit, within its limits) answering the sample stamped ``t_ns``, or None: nothing
        to send (refused or failed: counted; lockstep: ``sample`` waits for a preview covering it). Call only
        once a preview is taken; :meth:`record` then gives the step's state record."""
        preview: Any = self.preview
        if self.lockstep and not preview.at((t_ns - preview.origin_ns) * 1.0e-9)[1]:
            self.pending = sample  # lockstep: answer it with the reference at its stamp, never a held one
            return None
        dt = self.step_period(t_ns)
        if dt is None:
            return None
        t_s = (t_ns - preview.origin_ns) * 1.0e-9
        ref, ok = preview.at(t_s)
        law = self.law
        try:
            out = law.step(t_s, position, ref, dt)
            lo, hi = self._law_lo, self._law_hi
            law_cmd = tuple(lo if c < lo else (hi if c > hi else c) for c in map(float, out.command))
            cmd = law_cmd if self._convert is None else tuple(map(float, self._convert(law_cmd)))
        except (ValueError, ArithmeticError, IndexError) as err:
            self.faults.count("steps:failed", f"law step failed at t = {t_s:.4f} s: {err}")
            return None
        if not all(map(math.isfinite, cmd)):
            self.faults.count("steps:non_finite_command", f"non-finite command {cmd} at t = {t_s:.4f} s: not sent")
            return None
        lo, hi = self.u_lo, self.u_hi
        cmd = tuple(lo if c < lo else (hi if c > hi else c) for c in cmd)
        self._last_law_cmd = law_cmd
        self.steps += 1
        if not ok:
            self.steps_stale_reference += 1
        self._step = (t_ns, t_s, dt, ok, position, ref, out, law_cmd, cmd)
        return cmd

    def record(self) -> list[float]:
        """The last step's state record in the order of :attr:`state_layout` (CONTROLLER_STATE_FIELDS, then the
        gains: :attr:`gain_names` and the layout change when the law's gains do)."""
        t_ns, t_s, dt, ok, position, ref, out, law_cmd, cmd = self._step  # type: ignore[misc]
        gains = out.gains
        if tuple(gains) != self.gain_names:
            self.gain_names = tuple(gains)
            self.state_layout = controller_state_layout(self.n_joints, self.n_inputs, self.gain_names)
        # one flat list, no per-step dict (the wire checks the total count; each field has its values by construction)
        vals = [t_ns * 1.0e-9, t_s, dt, self.law_index, self.switches, 1.0 if ok else 0.0]
        # map over the values, not list comprehensions: each comprehension is a call of its own (Python 3.11)
        vals += map(position.__getitem__, self.joints)
        vals += map(_first, ref)
        vals += [r[1] if len(r) > 1 else 0.0 for r in ref]
        vals += self.law.velocity_estimate()
        vals += out.sliding
        vals += out.sliding_rate
        vals += law_cmd
        vals += map(float, map(bool, out.saturated))
        vals += cmd
        for v in gains.values():
            if isinstance(v, (int, float, np.floating, np.integer)):
                vals.append(v)
            else:
                vals += v
        return vals

    # -- law switch ----------------------------------------------------------------------------------------
    def switch(self, new: Law) -> float:
        """Install ``new`` bumplessly (see the module docstring); returns the experiment time of the last sample
        (NaN before any)."""
        old = self.law
        estimates = old.export_estimates()
        if self._last_law_cmd is not None and new.context.output_mode == old.context.output_mode:
            new.warm_start(self._last_law_cmd, estimates)
        elif self._last_law_cmd is not None:
            new.load_estimates(estimates)
        self._install(new)
        self.switches += 1
        preview = self.preview
        return (self._last_ns - preview.origin_ns) * 1.0e-9 if self._last_ns and preview else math.nan

    # -- diagnostics ---------------------------------------------------------------------------------------
    def diagnostic_values(self) -> tuple[bool, str, dict[str, Any]]:
        """(whether to warn, message, values) of the interval since the last call (steady clock)."""
        t, steps, stale, faults = self._mono_ns() * 1.0e-9, self.steps, self.steps_stale_reference, self.faults.total
        t0, steps0, stale0, faults0 = self._dg_prev
        self._dg_prev = (t, steps, stale, faults)
        rate = (steps - steps0) / (t - t0) if t > t0 else math.nan
        share = (stale - stale0) / (steps - steps0) if steps > steps0 else math.nan
        if self.preview is None:
            warn, text = True, "waiting for the reference: no commands sent"
        elif steps == steps0:
            warn, text = True, "no joint states: no commands sent"
        elif faults > faults0 or share > 0.0:
            warn, text = True, f"{faults - faults0} input faults, {100.0 * share:.1f} % of steps on a held reference"
        else:
            warn, text = False, f"law {self.law.name} on {self.law.context.config.surface}"
        values: dict[str, Any] = {
            "rate_hz": rate, "stale_fraction": share, "law": self.law.name, "switches": self.switches,
            "resets": self.resets, "faults_total": faults, "previews_rejected": self.previews_rejected,
        }
        values.update({f"faults {k}": n for k, n in self.faults.counts.items() if n})
        return warn, text, values
