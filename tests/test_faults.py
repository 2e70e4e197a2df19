"""Faults injected into real node processes (EGR, super-twisting on S2, localhost DDS, a domain of its own).

One scripted experiment is shared by the tests:

    t = 1.0 s  the controller is killed with SIGKILL: the plant's watchdog must apply the safe input within
               command_timeout_s plus one period and say so on /plant/diagnostics
    t = 1.6 s  a new controller process starts: control resumes, its law starts from fresh measurements
    t = 3.2 s  the plant is killed with SIGKILL and a new plant process starts: the controller sees the gap in
               /joint_states, resets its law (no stale integrator) and counts the reset on
               /controller/input_faults
    then 1.5 s of control with the new plant, and everything stops (the recorder writes the bag).

Independent expectations: the watchdog's trip is checked from the plant's own stamps (it must come at the first
tick after the timeout ran out); a fresh law stepped once on the first measurement after each restart (built
in this process, reference from the same preview grid) must give exactly the command the controller sent.
"""

from __future__ import annotations

import contextlib
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smc_control import bags
from smc_control.runtime import results
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.processes import NodeProcess, clean_dead_dds_segments, start_node
from smc_control.runtime.spec import NODE_MODULES, ExperimentSpec, unavailable_reason
from smc_msgs_py import topics
from smc_msgs_py.conversions import read_record
from smc_msgs_py.faults import INPUT_FAULT_TOPICS
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS
from smc_msgs_py.preview import Preview, PreviewError, read_preview

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

TIMEOUT_S = 0.05
PERIOD_S = 1.0e-3


@dataclass
class FaultRun:
    bag: Path
    origin_ns: int
    controller_kill_ns: int = 0
    controller_restart_ns: int = 0
    plant_kill_ns: int = 0
    plant_restart_ns: int = 0
    previews: list[Preview] = field(default_factory=list)
    controller_faults: dict[str, float] = field(default_factory=dict)
    exit_codes: dict[str, int] = field(default_factory=dict)
    killed_codes: dict[str, int] = field(default_factory=dict)


def _kill(exp: Experiment, name: str) -> int:
    proc = exp.procs.pop(name)  # not a death check_alive should report
    proc.send(signal.SIGKILL)
    assert proc.wait(10.0), f"{name} did not die on SIGKILL"
    proc.close_log()
    clean_dead_dds_segments()
    return int(proc.returncode or 0)


def _restart(exp: Experiment, name: str) -> NodeProcess:
    proc = start_node(name, NODE_MODULES[name], run_dir=exp.run_dir / f"restart_{name}",
                      params_file=exp.run_dir / "params.yaml", domain_id=exp.spec.domain_id, transport=exp.transport)
    exp.procs[name] = proc
    return proc


def _wait_for(exp: Experiment, done: Any, timeout_s: float, what: str) -> None:
    assert exp.monitor is not None
    deadline = time.monotonic() + timeout_s
    while not done():
        exp.check_alive()
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        exp.monitor.spin(0.05)


@pytest.fixture(scope="module")
def fault_run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[FaultRun]:
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py import qos

    tmp = tmp_path_factory.mktemp("faults")
    spec = ExperimentSpec(bag=tmp / "bag", run_dir=tmp / "run", domain_id=module_domain_id, start_delay_s=0.5,
                          params={"plant": {"command_timeout_s": str(TIMEOUT_S)}},
                          dds_transport="udp")  # processes are killed here, as in smc run --fault (docs/safety.md)
    exp = Experiment(spec)
    out: FaultRun | None = None
    try:
        exp.start()
        out = FaultRun(spec.bag, exp.wait_for_origin())
        mon = exp.monitor
        assert mon is not None
        run = out

        def on_preview(msg: Any) -> None:
            with contextlib.suppress(PreviewError):
                run.previews.append(read_preview(msg))

        def on_faults(msg: Any) -> None:
            run.controller_faults = {k: float(v[0]) for k, v in read_record(msg).items()}

        mon.node.create_subscription(Float64MultiArray, topics.REFERENCE, on_preview, qos.RECORD)
        mon.node.create_subscription(Float64MultiArray, INPUT_FAULT_TOPICS["controller"], on_faults, qos.RECORD)
        exp.wait_until(1.0)
        out.controller_kill_ns = time.time_ns()
        out.killed_codes["controller"] = _kill(exp, "controller")
        exp.wait_until(1.6)
        out.controller_restart_ns = time.time_ns()
        _restart(exp, "controller")
        n_events = len(mon.diag_events)
        _wait_for(exp, lambda: any(e["event"] == DIAGNOSTIC_EVENTS["commands_resumed"]
                                   for e in mon.diag_events[n_events:]), 30.0, "commands from the new controller")
        exp.wait_until(max(3.2, exp.experiment_time() + 1.0))
        old_steps = float((mon.last_diag or {}).get("steps", float("inf")))
        out.plant_kill_ns = time.time_ns()
        out.killed_codes["plant"] = _kill(exp, "plant")
        # a restart always leaves a pause longer than the controller's gap_reset_s (0.5 s): a fast machine can
        # restart the plant process in less, and the test is about the reset, not the start-up time
        time.sleep(0.8)
        out.plant_restart_ns = time.time_ns()
        _restart(exp, "plant")

        def new_plant_commanded() -> bool:
            # the new plant's one-shot "commands resumed" event can be published before the monitor has
            # discovered the new publisher (volatile QoS), so wait on its periodic record instead: a step
            # counter that started again from zero, with commands accepted
            rec = mon.last_diag
            return bool(rec) and rec["steps"] < old_steps and rec["commands_accepted"] > 0

        _wait_for(exp, new_plant_commanded, 30.0, "commands to the new plant")
        exp.wait_until(exp.experiment_time() + 1.5)
    finally:
        codes = exp.stop()
    assert out is not None
    out.exit_codes = codes
    yield out


def _events(diag: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.nonzero(diag["event"][:, 0] == DIAGNOSTIC_EVENTS[name])[0]


def _event_timeline(diag: dict[str, np.ndarray], stamp_ns: np.ndarray, fault_run: FaultRun) -> str:
    """The plant's events relative to the controller's restart (for a failure message)."""
    names = {v: k for k, v in DIAGNOSTIC_EVENTS.items()}
    rows = [f"{(stamp_ns[i] - fault_run.controller_restart_ns) * 1e-6:+.1f} ms {names.get(int(e), e)}"
            for i, e in enumerate(diag["event"][:, 0]) if int(e) != DIAGNOSTIC_EVENTS["periodic"]]
    kill = (fault_run.plant_kill_ns - fault_run.controller_restart_ns) * 1e-6
    return f"events after the controller restart (plant killed at +{kill:.1f} ms): " + "; ".join(rows)


def test_killed_processes_died_and_the_others_stopped_cleanly(fault_run: FaultRun) -> None:
    assert fault_run.killed_codes == {"controller": -signal.SIGKILL, "plant": -signal.SIGKILL}
    assert fault_run.exit_codes == dict.fromkeys(("reference", "controller", "plant", "recorder"), 0)
    report = bags.check_bag(fault_run.bag, topics.EXPERIMENT_TOPICS)
    assert report.ok, report.summary()


def test_watchdog_trips_at_the_first_tick_after_the_timeout_with_the_safe_input(fault_run: FaultRun) -> None:
    from smc_control.simulator import make_plant

    diag = results.diagnostics(fault_run.bag)
    stamp_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    trips = _events(diag, "watchdog_tripped")
    after_kill = trips[(stamp_ns[trips] > fault_run.controller_kill_ns)
                       & (stamp_ns[trips] < fault_run.controller_restart_ns + int(30e9))]
    assert after_kill.size >= 1, "no watchdog event after the controller was killed"
    i = int(after_kill[0])
    age_s = float(diag["command_age_s"][i, 0])
    assert diag["command_timeout_s"][i, 0] == pytest.approx(TIMEOUT_S)
    assert diag["watchdog_active"][i, 0] == 1.0
    safe = make_plant("egr").safe_input()
    np.testing.assert_array_equal(diag["applied_input"][i], np.asarray(safe, dtype=float))
    # from the plant's own stamps: the last command came at trip - age; the tick before the trip was still within
    # the timeout, so the trip came at the first tick after it ran out (within timeout + one tick period)
    js = bags.read_joint_states(fault_run.bag)
    k = int(np.argmin(np.abs(js.t_stamp_ns - stamp_ns[i])))
    assert abs(int(js.t_stamp_ns[k]) - int(stamp_ns[i])) < 1000, "the trip record's stamp is a /joint_states tick"
    t_trip = int(js.t_stamp_ns[k])  # exact ns (the record's float seconds resolve about 0.24 us)
    t_prev = int(js.t_stamp_ns[k - 1])
    t_last_cmd = t_trip - round(age_s * 1e9)
    assert (t_prev - t_last_cmd) * 1e-9 <= TIMEOUT_S + 2e-6
    assert age_s > TIMEOUT_S
    assert age_s <= TIMEOUT_S + (t_trip - t_prev) * 1e-9 + 1e-6
    print(f"watchdog: tripped {age_s * 1e3:.2f} ms after the last command (timeout {TIMEOUT_S * 1e3:g} ms, "
          f"tick period there {(t_trip - t_prev) * 1e-6:.2f} ms)")
    # periodic records while tripped show the safe input
    tripped = (stamp_ns > t_trip) & (diag["watchdog_active"][:, 0] == 1.0)
    assert np.count_nonzero(tripped) >= 1
    assert np.all(diag["applied_input"][tripped] == np.asarray(safe, dtype=float))


def test_control_resumes_when_a_controller_comes_back(fault_run: FaultRun) -> None:
    diag = results.diagnostics(fault_run.bag)
    stamp_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    resumed = _events(diag, "commands_resumed")
    after = resumed[(stamp_ns[resumed] > fault_run.controller_restart_ns)
                    & (stamp_ns[resumed] < fault_run.plant_kill_ns)]
    assert after.size == 1, _event_timeline(diag, stamp_ns, fault_run)
    later = (stamp_ns > stamp_ns[after[0]]) & (stamp_ns < fault_run.plant_kill_ns)
    assert np.count_nonzero(later) >= 2
    assert np.all(diag["watchdog_active"][later, 0] == 0.0)


def _fresh_first_command(fault_run: FaultRun, t_s: float, position: float) -> tuple[float, float]:
    """(law command, sliding) of a freshly built controller law stepped once on this sample."""
    from smc_control.controller_schema import build_law, controller_parameter_specs
    from smc_control.simulator import make_plant

    specs, laws = controller_parameter_specs("egr", "s2")
    values = {name: spec.default for name, spec in specs.items()}
    law = build_law(values, make_plant("egr"), laws, PERIOD_S)
    preview = next(p for p in reversed(fault_run.previews) if p.t_first_s <= t_s <= p.t_last_s)
    ref, ok = preview.at(t_s)
    assert ok
    out = law.step(t_s, (position,), ref, PERIOD_S)
    return float(out.command[0]), float(out.sliding[0])


def _first_record_after(state: results.StateSeries, t_ns: int) -> int:
    stamp_ns = np.round(state["stamp_s"][:, 0] * 1e9).astype(np.int64)
    idx = np.nonzero(stamp_ns > t_ns)[0]
    assert idx.size, "no controller record after the restart"
    return int(idx[0])


def test_restarted_controller_starts_from_fresh_measurements(fault_run: FaultRun) -> None:
    # The recorder matches a restarted node's publishers only after discovery, so the new controller's very first
    # records may be missing from the bag (measured below); the exact first-step check is the plant-restart test
    # (same controller process, same reset path). Here: no spike from a differentiator or integrator that does
    # not start from the measurement. A differentiator started at 0 rad with the valve at about 1.5 rad would
    # show velocity estimates of hundreds of rad/s in the first milliseconds.
    state = results.read_state(fault_run.bag)
    diag = results.diagnostics(fault_run.bag)
    stamp = state["stamp_s"][:, 0]
    i = _first_record_after(state, fault_run.controller_restart_ns)
    resumed = _events(diag, "commands_resumed")
    # the plant may take its commands only some time after the new controller's first record: until the killed
    # controller's endpoint leaves the graph, the plant sees two command sources and keeps its safe output
    t_resumed = [t for t in diag["stamp_s"][resumed, 0]
                 if fault_run.controller_restart_ns < t * 1e9 < fault_run.plant_kill_ns]
    stamp_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)
    assert t_resumed, "the plant saw no command from the restarted controller; " + _event_timeline(diag, stamp_ns,
                                                                                                   fault_run)
    print(f"restarted controller: first record {(stamp[i] - fault_run.controller_restart_ns * 1e-9) * 1e3:.1f} ms "
          f"after the restart, the plant's commands resumed {(t_resumed[0] - stamp[i]) * 1e3:+.1f} ms after it")
    from smc_control.simulator import make_plant

    plant = make_plant("egr")
    u_lo, u_hi = plant.input_limits
    # The valve cannot turn faster than the motor's no-load speed at full supply, V / K_a (about 32 rad/s): while
    # the controller was dead the spring closed the valve, so the new controller's first move is a large one at
    # up to full voltage (the envelope of the run before the kill is no bound for it). 1.5 x leaves room for the
    # differentiator's transient; a differentiator started away from the measurement shows hundreds of rad/s.
    p = plant.params
    w_limit = 1.5 * p.supply_v / p.motor_constant_nm_per_a()  # type: ignore[attr-defined]
    early = (stamp >= stamp[i]) & (stamp < stamp[i] + 0.1) & (stamp < fault_run.plant_kill_ns * 1e-9)
    assert np.count_nonzero(early) > 10
    v_early = np.abs(state["velocity_estimate_rad_s"][early, 0])
    assert float(np.max(v_early)) <= w_limit, (np.max(v_early), w_limit)
    assert np.all((state["command"][early, 0] >= u_lo) & (state["command"][early, 0] <= u_hi))
    # and the estimate agrees with the measured motion: the valve's own velocity from the plant's samples
    js = bags.read_joint_states(fault_run.bag)
    near = (js.t_stamp_s >= stamp[i]) & (js.t_stamp_s < stamp[i] + 0.1)
    w_true = float(np.max(np.abs(js.velocity[near, 0])))
    assert w_true <= p.supply_v / p.motor_constant_nm_per_a()  # type: ignore[attr-defined]
    print(f"after the controller restart: estimate up to {np.max(v_early):.2f} rad/s, valve up to {w_true:.2f} rad/s")
    assert float(np.max(v_early)) <= 1.5 * w_true + 1.0  # no spike beyond the motion the plant made


def test_plant_restart_resets_the_law_and_leaves_no_stale_integrator(fault_run: FaultRun) -> None:
    state = results.read_state(fault_run.bag)
    i = _first_record_after(state, fault_run.plant_restart_ns)
    stamp = state["stamp_s"][:, 0]
    assert stamp[i] - stamp[i - 1] > 0.5  # the gap the controller saw
    assert state["velocity_estimate_rad_s"][i, 0] == 0.0
    assert state["dt_s"][i, 0] == pytest.approx(PERIOD_S)
    t_s = float(state["t_s"][i, 0])
    command, _ = _fresh_first_command(fault_run, t_s, float(state["position_rad"][i, 0]))
    # equal to a fresh law's first command: the integrator restarted from zero (before the gap it was not zero,
    # so a stale one would give another command)
    assert state["law_command"][i, 0] == pytest.approx(command, rel=1e-9, abs=1e-12)
    assert fault_run.controller_faults.get("joint_states:gap_reset", 0.0) == 1.0
