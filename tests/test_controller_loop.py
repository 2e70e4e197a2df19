"""The controller's per-sample logic without ROS (smc_control.controller_loop): stamp rules, resets, the period's
bound, clipping, refusal of a non-finite command, the bumpless switch and the parameter change's one build."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import pytest

from smc_control.controller_loop import (
    BACKWARD_RESET_SAMPLES,
    CONTROLLER_FAULTS,
    MAX_DT_FACTOR,
    ControllerLoop,
    law_for_change,
)
from smc_control.controller_schema import build_law, controller_parameter_specs
from smc_control.simulator import make_plant
from smc_msgs_py.faults import InputFaults
from smc_msgs_py.layouts import GAIN_PREFIX
from smc_msgs_py.param_specs import changed_values
from smc_msgs_py.preview import Preview
from smc_msgs_py.schema import ParameterError

PERIOD_S = 1.0e-3
MS = 1_000_000
ORIGIN_NS = 1_000 * 1_000_000_000  # the experiment's origin on the node's clock
REFERENCE_RAD = 0.3


class Clocks:
    """The node's clock and the steady clock (ns), moved by hand."""

    def __init__(self) -> None:
        self.now = ORIGIN_NS
        self.mono = 5 * 1_000_000_000


@pytest.fixture(scope="module")
def schema() -> tuple[dict[str, Any], dict[str, Any], Any]:
    specs, laws = controller_parameter_specs("egr")
    return specs, laws, make_plant("egr")


def _values(schema: Any, **changes: Any) -> dict[str, Any]:
    specs, _, _ = schema
    return changed_values("controller", specs, {k: s.default for k, s in specs.items()}, changes)


def _preview() -> Preview:
    n = 20_000  # -1 s .. 19 s of experiment time, a constant reference
    return Preview(origin_ns=ORIGIN_NS, t_first_s=-1.0, dt_s=1.0e-3, n_samples=n, n_joints=1, n_derivatives=3,
                   values=[REFERENCE_RAD, 0.0, 0.0] * n)


def _loop(schema: Any, clocks: Clocks, *, lockstep: bool = False, **changes: Any) -> ControllerLoop:
    _, laws, plant = schema
    values = _values(schema, **changes)
    faults = InputFaults(CONTROLLER_FAULTS, lambda _text: None, lambda: clocks.now * 1.0e-9)
    loop = ControllerLoop(plant, build_law(values, plant, laws, PERIOD_S), faults, period_s=PERIOD_S,
                          lockstep=lockstep, gap_reset_s=values["gap_reset_s"],
                          stamp_tolerance_s=values["stamp_tolerance_s"], now_ns=lambda: clocks.now,
                          mono_ns=lambda: clocks.mono)
    assert loop.take_preview(_preview())
    return loop


def _feed(loop: ControllerLoop, clocks: Clocks, t_ns: int, position: float = 0.29,
          mono_step_ns: int = MS) -> tuple[float, ...] | None:
    """One sample stamped ``t_ns``, arriving when the node's clock reads it and 1 ms of steady clock later."""
    clocks.now = max(clocks.now, t_ns)
    clocks.mono += mono_step_ns
    return loop.step(t_ns, (position,))


def _field(loop: ControllerLoop, name: str) -> list[float]:
    return loop.record()[loop.state_layout.slice(name)]


def _run(loop: ControllerLoop, clocks: Clocks, n: int, position: float = 0.29) -> int:
    """``n`` samples 1 ms apart from the origin; returns the stamp of the last."""
    t = ORIGIN_NS
    for i in range(n):
        t = ORIGIN_NS + i * MS
        assert _feed(loop, clocks, t, position) is not None
    return t


def test_a_gap_in_the_stamps_resets_the_law_and_steps_it_with_the_nominal_period(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks, gap_reset_s=0.5)
    t = _run(loop, clocks, 5)
    assert loop.resets == 0
    assert _feed(loop, clocks, t + 400 * MS) is not None  # below gap_reset_s: no reset
    assert loop.resets == 0
    assert _feed(loop, clocks, t + 1_000 * MS) is not None  # 0.6 s after the last: reset
    assert loop.resets == 1 and loop.faults.counts["joint_states:gap_reset"] == 1
    assert _field(loop, "dt_s") == [PERIOD_S]


def test_a_pause_on_the_steady_clock_resets_the_law_and_skips_the_samples_queued_meanwhile(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks, gap_reset_s=0.5)
    t = _run(loop, clocks, 5)
    clocks.now = t + 800 * MS  # this process was stopped 0.8 s: the samples taken meanwhile wait in DDS
    assert _feed(loop, clocks, t + MS, mono_step_ns=800 * MS) is None
    assert loop.resets == 1 and loop.faults.counts["joint_states:queued_in_pause"] == 1
    assert _feed(loop, clocks, t + 2 * MS) is None
    assert loop.faults.counts["joint_states:queued_in_pause"] == 2
    assert _feed(loop, clocks, t + 800 * MS) is not None  # taken after the pause: stepped, nominal period
    assert _field(loop, "dt_s") == [PERIOD_S] and loop.resets == 1


def test_stamps_going_back_are_skipped_and_the_fifth_in_a_row_resets(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks)
    t = _run(loop, clocks, 5)
    back = t - 100 * MS
    for i in range(BACKWARD_RESET_SAMPLES - 1):
        assert _feed(loop, clocks, back + i * MS if i else t) is None
    assert loop.faults.counts["joint_states:stamp_not_increasing"] == BACKWARD_RESET_SAMPLES - 1
    assert loop.resets == 0
    assert _feed(loop, clocks, back) is not None  # a new time base: taken, the law reset
    assert loop.resets == 1 and _field(loop, "dt_s") == [PERIOD_S]
    assert _feed(loop, clocks, back + MS) is not None and _field(loop, "dt_s") == [pytest.approx(PERIOD_S)]


def test_a_stamp_too_far_ahead_or_behind_the_node_clock_is_refused(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks, stamp_tolerance_s=1.0, gap_reset_s=10.0)
    t = _run(loop, clocks, 3)
    clocks.now = t + 10 * MS
    assert loop.step(t + 1_200 * MS, (0.29,)) is None  # 1.19 s ahead
    assert loop.faults.counts["joint_states:stamp_future"] == 1
    assert loop.step(t - 1_200 * MS, (0.29,)) is None  # 1.21 s old
    assert loop.faults.counts["joint_states:stamp_past"] == 1
    assert loop.step(t + 900 * MS, (0.29,)) is not None  # within the tolerance
    loop.set_stamp_rules(10.0, 0.0)  # 0: no check
    assert loop.step(t + 5_000 * MS, (0.29,)) is not None
    assert loop.steps == 5 and loop.faults.total == 2


def test_the_period_is_bounded_to_a_few_nominal_periods(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks)
    t = _run(loop, clocks, 3)
    assert _field(loop, "dt_s") == [pytest.approx(PERIOD_S)]
    assert _feed(loop, clocks, t + 20 * MS) is not None  # a 20 ms gap (below gap_reset_s)
    assert _field(loop, "dt_s") == [pytest.approx(MAX_DT_FACTOR * PERIOD_S)] and loop.resets == 0


class _Forced:
    """A law's step with its command replaced (a law gone wrong, or one ignoring its bound)."""

    def __init__(self, step: Any, command: tuple[float, ...] | None) -> None:
        self.step, self.command = step, command

    def __call__(self, *args: Any) -> Any:
        out = self.step(*args)
        if self.command is None:
            raise ArithmeticError("diverged")
        return dataclasses.replace(out, command=self.command)


def test_the_command_is_clipped_to_output_limit_then_to_the_plants_limits(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks, output_limit=0.5)
    t = _run(loop, clocks, 3)
    law = loop.law
    law.step = _Forced(law.step, (100.0,))  # type: ignore[method-assign]
    assert _feed(loop, clocks, t + MS) == (0.5,)
    assert _field(loop, "law_command") == [0.5] and _field(loop, "command") == [0.5]
    law.step = _Forced(law.step.step, (-100.0,))  # type: ignore[attr-defined,method-assign]
    assert _feed(loop, clocks, t + 2 * MS) == (-0.5,)

    unbounded = _loop(schema, Clocks())
    t = _run(unbounded, clocks, 3)
    law = unbounded.law
    law.step = _Forced(law.step, (1.0e6,))  # type: ignore[method-assign]
    assert _feed(unbounded, clocks, t + MS) == (unbounded.u_hi,)
    assert unbounded.u_hi < 1.0e6


def test_a_non_finite_or_failed_step_sends_nothing_and_is_counted(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks)
    t = _run(loop, clocks, 3)
    steps, last = loop.steps, loop.record()
    real = loop.law.step
    loop.law.step = _Forced(real, (math.nan,))  # type: ignore[method-assign]
    assert _feed(loop, clocks, t + MS) is None
    assert loop.faults.counts["steps:non_finite_command"] == 1
    loop.law.step = _Forced(real, None)  # type: ignore[method-assign]
    assert _feed(loop, clocks, t + 2 * MS) is None
    assert loop.faults.counts["steps:failed"] == 1
    assert loop.steps == steps and loop.record() == last  # the record is still the last good step's


def test_the_state_record_follows_its_layout(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks)
    t = _run(loop, clocks, 3)
    cmd = _feed(loop, clocks, t + MS, position=0.25)
    vals = loop.record()
    layout = loop.state_layout
    assert len(vals) == layout.size and loop.gain_names
    assert all(GAIN_PREFIX + g in layout.names() for g in loop.gain_names)
    assert vals[layout.slice("stamp_s")] == [(t + MS) * 1.0e-9]
    assert vals[layout.slice("t_s")] == [pytest.approx(3 * PERIOD_S)]
    assert vals[layout.slice("position_rad")] == [0.25]
    assert vals[layout.slice("reference_rad")] == [REFERENCE_RAD]
    assert vals[layout.slice("reference_ok")] == [1.0]
    assert tuple(vals[layout.slice("command")]) == cmd


def test_lockstep_keeps_a_sample_the_preview_does_not_cover_until_one_does(schema: Any) -> None:
    clocks = Clocks()
    loop = _loop(schema, clocks, lockstep=True)
    beyond = ORIGIN_NS + 30 * 1_000 * MS  # 30 s: after the preview's last sample
    assert loop.step(beyond, (0.29,), "sample") is None
    assert loop.pending == "sample" and loop.steps == 0
    later = dataclasses.replace(_preview(), t_first_s=29.0)
    assert loop.take_preview(later)
    assert loop.take_pending() == "sample" and loop.pending is None
    assert loop.step(beyond, (0.29,)) is not None and _field(loop, "reference_ok") == [1.0]


def test_a_switch_is_bumpless_first_command_after_equals_last_before(schema: Any) -> None:
    _, laws, plant = schema
    clocks = Clocks()
    loop = _loop(schema, clocks)
    near = REFERENCE_RAD + 5.0e-5  # 50 urad off: a command inside the bound, most of it the law's integrator
    t = _run(loop, clocks, 200, near)
    last = _field(loop, "law_command")
    assert _field(loop, "saturated") == [0.0] and loop._law_lo < last[0] < loop._law_hi
    values = _values(schema, **{"super_twisting.k1": 2.0 * _values(schema)["super_twisting.k1"]})
    new = law_for_change(values, ("super_twisting.k1",), plant, laws, PERIOD_S)
    assert new is not None
    loop.switch(new)
    assert loop.law is new and loop.switches == 1
    first = _feed(loop, clocks, t + MS, near)
    assert first is not None and first[0] == pytest.approx(last[0], abs=1e-9)
    assert _field(loop, "law_switches") == [1]
    # another law in the same unit: bumpless too
    values = _values(schema, law="twisting")
    loop.switch(law_for_change(values, ("law",), plant, laws, PERIOD_S))  # type: ignore[arg-type]
    last = first
    first = _feed(loop, clocks, t + 2 * MS, near)
    assert loop.law.name == "twisting" and first is not None and first[0] == pytest.approx(last[0], abs=1e-9)


def test_a_change_builds_the_law_once_and_the_stamp_rules_alone_build_none(schema: Any,
                                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    _, laws, plant = schema
    gains_type = laws["super_twisting"].params_type
    built: list[Any] = []
    real_init = gains_type.__post_init__

    def counting(self: Any) -> None:
        real_init(self)
        built.append(self)

    monkeypatch.setattr(gains_type, "__post_init__", counting)
    values = _values(schema, **{"super_twisting.k1": 200.0})
    new = law_for_change(values, ("super_twisting.k1",), plant, laws, PERIOD_S)
    assert new is not None and new.params.k1 == 200.0  # type: ignore[attr-defined]
    assert sum(1 for p in built if p.k1 == 200.0) == 1
    assert law_for_change(_values(schema, gap_reset_s=2.0), ("gap_reset_s",), plant, laws, PERIOD_S) is None
    # an inactive law's gains are checked with their cross-field rules (twisting: r1 > r2)
    bad = _values(schema, **{"twisting.r1": 1.0, "twisting.r2": 2.0})
    with pytest.raises(ParameterError):
        law_for_change(bad, ("twisting.r1", "twisting.r2"), plant, laws, PERIOD_S)

