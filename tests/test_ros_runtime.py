"""The nodes as real processes over real DDS (localhost, a domain of this module's own).

One scripted experiment (EGR, super-twisting on S2, a few seconds) is shared by most tests:

    t = 0.3 s  commands the plant must refuse (a torque command to the voltage plant, a malformed one)
    t = 0.5 s  parameters that must be refused (unknown law, bad surface, out of range, wrong type, read-only)
               and one plant condition that must be taken (temperature_c)
    t = 1.5 s  the law is switched to quasi-continuous through the parameter service
    t = 2.5 s  the controller is stopped (SIGINT): the plant's watchdog must trip
    t = 3.0 s  everything stops

and the tests read the bag the recorder wrote. A second test runs ``smc run`` itself.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import reaped, smc_in_process

from smc_control import bags
from smc_control.runtime import results
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.spec import ExperimentSpec, unavailable_reason
from smc_msgs_py import topics
from smc_msgs_py.layouts import DIAGNOSTIC_EVENTS, PREVIEW_DIM_LABELS
from smc_msgs_py.preview import read_preview
from smc_msgs_py.spinning import MAX_CATCH_UP_PERIODS

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

SWITCH_TO = "quasi_continuous"
SAMPLE_IN_FLIGHT_NS = 2_000_000
"""A sample stamped by the plant up to this long (two periods: its transport and queueing) before the switch
call started may still reach the controller after the switch, and show the new law."""
TIMEOUT_S = 0.05
BAD_PARAMS: list[tuple[str, dict[str, Any], str]] = [
    ("controller", {"law": "nope"}, "nope"),
    ("controller", {"surface": "s3"}, "surface"),
    ("controller", {"super_twisting.k1": -1.0}, "super_twisting.k1"),
    ("controller", {"lambda_per_s": "fast"}, "type"),
    ("plant", {"inertia_kg_m2": 1.0}, "inertia_kg_m2"),
]


@dataclass
class Run:
    bag: Path
    run_dir: Path
    origin_ns: int
    refused: list[tuple[str, dict[str, Any], list[tuple[bool, str]]]] = field(default_factory=list)
    after_refusals: dict[str, Any] = field(default_factory=dict)
    condition: list[tuple[bool, str]] = field(default_factory=list)
    switch_window_ns: tuple[int, int] = (0, 0)
    switch_result: list[tuple[bool, str]] = field(default_factory=list)
    stop_ns: int = 0
    bad_commands_ns: tuple[int, int] = (0, 0)
    exit_codes: dict[str, int] = field(default_factory=dict)


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[Run]:
    tmp = tmp_path_factory.mktemp("runtime")
    spec = ExperimentSpec(bag=tmp / "bag", run_dir=tmp / "run", duration_s=3.0, domain_id=module_domain_id,
                          start_delay_s=0.5, params={"plant": {"command_timeout_s": str(TIMEOUT_S)}})
    exp = Experiment(spec)
    try:
        exp.start()
        out = Run(spec.bag, exp.run_dir, exp.wait_for_origin())
        exp.wait_until(0.3)
        out.bad_commands_ns = _send_bad_commands(exp)
        exp.wait_until(0.5)
        for node, values, _ in BAD_PARAMS:
            out.refused.append((node, values, exp.set_parameters(node, values)))
        out.after_refusals = exp.get_parameters("controller", ["law", "surface", "super_twisting.k1",
                                                               "lambda_per_s"])
        out.condition = exp.set_parameters("plant", {"temperature_c": 100.0})
        exp.wait_until(1.5)
        t0 = time.time_ns()
        out.switch_result = exp.set_parameters("controller", {"law": SWITCH_TO})
        out.switch_window_ns = (t0, time.time_ns())
        exp.wait_until(2.5)
        out.stop_ns = time.time_ns()
        exp.stop_node("controller")
        exp.wait_until(3.0)
    finally:
        out_codes = exp.stop()
    out.exit_codes = out_codes
    yield out


N_BAD_COMMANDS = 20
"""The plant reads the newest command at each tick: a bad one is read only when no controller command came after
it in that period (about one in two), so enough are sent that some surely are."""


def _send_bad_commands(exp: Experiment) -> tuple[int, int]:
    """Publish commands the plant must refuse from the monitor's node; (first, last) send times (ns)."""
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py import qos
    from smc_msgs_py.conversions import make_command_msg, set_float_data

    assert exp.monitor is not None
    node = exp.monitor.node
    pub = node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
    deadline = time.monotonic() + 5.0
    while pub.get_subscription_count() < 2 and time.monotonic() < deadline:  # the plant and the recorder
        exp.monitor.spin(0.02)
    exp.monitor.spin(0.3)  # matched on this side; give the readers' side time to match too (best effort)
    torque = make_command_msg("torque", 1)
    set_float_data(torque, [0.01])
    two = make_command_msg("voltage", 2)
    first = time.time_ns()
    for k in range(N_BAD_COMMANDS):
        pub.publish(torque if k % 2 else two)
        exp.monitor.spin(0.01)
    last = time.time_ns()
    node.destroy_publisher(pub)
    return first, last


def _state(run: Run) -> results.StateSeries:
    return results.read_state(run.bag)


def test_bag_is_whole_with_every_topic_and_clean_exits(run: Run) -> None:
    report = bags.check_bag(run.bag, topics.EXPERIMENT_TOPICS)
    assert report.ok, report.summary()
    assert run.exit_codes == {name: 0 for name in ("reference", "controller", "plant", "recorder")}, run.exit_codes
    js = bags.read_joint_states(run.bag)
    assert js.names == ("valve",)
    period = np.diff(js.t_stamp_ns) * 1e-9
    assert np.median(period) == pytest.approx(1.0e-3, rel=0.05)  # the plant's 1 kHz tick
    assert np.all(period > 0.0)
    # effort is the applied motor torque: a closed valve held by the controller needs some
    assert np.nanmax(np.abs(js.effort)) > 0.0


def test_messages_follow_their_layouts(run: Run) -> None:
    cmds = bags.read_float_arrays(run.bag, topics.CONTROLLER_COMMANDS)
    # the unit, then the stamp of the sample the command answers (docs/runtime.md, "Fresh commands only")
    assert cmds.labels[0] == "volts" and cmds.labels[1].startswith("stamp_ns=") and cmds.sizes == (1, 1)
    (_, first_ref), *_ = bags.read_messages(run.bag, topics.REFERENCE)
    preview = read_preview(first_ref)
    assert tuple(d.label for d in first_ref.layout.dim) == PREVIEW_DIM_LABELS
    assert preview.origin_ns == run.origin_ns
    diag = results.diagnostics(run.bag)
    assert set(diag) >= {"watchdog_active", "share_without_fresh_command", "commands_rejected"}


def test_no_period_of_the_plant_clock_is_lost_silently(run: Run) -> None:
    """Every period since the first tick is either a published sample or counted as skipped (``ticks_missed``),
    and every sample the plant counted between two records is in the bag: the clock keeps its phase and says what
    it could not do."""
    diag = results.diagnostics(run.bag)
    rows = np.nonzero(diag["event"][:, 0] == 0)[0]
    first, last = rows[0], rows[-1]
    steps, missed = diag["steps"][:, 0].astype(int), diag["ticks_missed"][:, 0].astype(int)
    caught_up = int(diag["ticks_caught_up"][last, 0])
    # at each record: the periods elapsed since the first tick against those ticked or counted as skipped. At the
    # moment of a record the clock may be behind by up to MAX_CATCH_UP_PERIODS periods it has yet to tick (it
    # catches them up next; further behind it skips and counts them), as on a loaded machine (CI at load 2.6:
    # 3438 ticked, 0 skipped, 3443 elapsed); a period lost silently would stay in every later record's gap
    timed = rows[steps[rows] > 1]  # (the rate needs two ticks)
    elapsed_s = (steps[timed] - 1) / diag["mean_rate_hz"][timed, 0]   # since the plant's first tick
    gap = np.round(elapsed_s / 1e-3).astype(int) + 1 - (steps[timed] + missed[timed])
    assert np.all((gap >= -2) & (gap <= MAX_CATCH_UP_PERIODS + 2)), gap
    assert np.min(gap[len(gap) // 2:]) <= 2, gap  # caught up at some record of the second half: nothing lost
    assert 0 <= caught_up <= steps[last]
    js = bags.read_joint_states(run.bag, topics.JOINT_STATES)
    t_ns = np.round(diag["stamp_s"][:, 0] * 1e9).astype(np.int64)   # stamp_s is a float: 0.24 us of rounding
    inside = int(np.sum((js.t_stamp_ns > t_ns[first] + 1000) & (js.t_stamp_ns <= t_ns[last] + 1000)))
    assert inside == steps[last] - steps[first]


def test_commands_in_the_wrong_unit_or_shape_are_refused_and_counted(run: Run) -> None:
    diag = results.diagnostics(run.bag)
    stamp = diag["stamp_s"][:, 0] * 1e9
    rejected = diag["commands_rejected"][:, 0]
    assert np.all(rejected[stamp < run.bad_commands_ns[0]] == 0.0)
    # the plant reads the newest command at each tick: a bad one may be overtaken by the controller's next one
    # before the tick, so not all of them are read; those that are are refused, none accepted
    after = rejected[stamp > run.bad_commands_ns[1] + 0.2e9]
    assert after.size and np.all(after == after[0]) and 1 <= after[0] <= N_BAD_COMMANDS
    # the plant kept going: no gap in its samples around the refused commands
    js = bags.read_joint_states(run.bag)
    around = (js.t_stamp_ns > run.bad_commands_ns[0] - 0.1e9) & (js.t_stamp_ns < run.bad_commands_ns[1] + 0.1e9)
    assert np.count_nonzero(around) > 100


def test_controller_uses_the_reference_at_the_sample_time(run: Run) -> None:
    from smc_control.simulator import make_trajectory

    state = _state(run)
    t = state["t_s"][:, 0]
    stamp = state["stamp_s"][:, 0]
    # experiment time is the sample's stamp minus the origin, nothing else
    np.testing.assert_allclose(t, stamp - run.origin_ns * 1e-9, atol=2e-6)
    traj = make_trajectory("egr_benchmark", {})

    def r(x: float) -> float:
        return float(traj.sample(x)[0][0])

    live = np.nonzero((t >= 0.0) & (state["reference_ok"][:, 0] == 1.0))[0]
    assert live.size > 1000
    checked = 0
    h = 0.25e-3
    for i in live:
        x = float(t[i])
        # where the trajectory is a cubic over the last preview period (1 ms), the reference must be r(t) itself;
        # a 4th finite difference tells where it is not (a step or a kink: there the preview quantizes to 1 ms)
        p = [r(x - j * h) for j in range(5)]
        if abs(p[0] - 4 * p[1] + 6 * p[2] - 4 * p[3] + p[4]) > 1e-9:
            continue
        checked += 1
        assert state["reference_rad"][i, 0] == pytest.approx(p[0], abs=1e-7), f"t = {x:.6f} s"
    assert checked > 0.9 * live.size
    assert np.all(state["reference_rad"][t < 0.0, 0] == r(0.0))  # the pre-roll holds r(0)


def test_bad_parameters_are_refused_with_their_reason_and_change_nothing(run: Run) -> None:
    for (node, values, _), (_, _, answer) in zip(BAD_PARAMS, run.refused, strict=True):
        assert len(answer) == 1
        ok, reason = answer[0]
        expected = next(text for n, v, text in BAD_PARAMS if n == node and v == values)
        assert not ok, f"{node} {values} was accepted"
        assert expected in reason, f"{node} {values}: reason {reason!r} does not name {expected!r}"
    assert "accepted" in run.refused[0][2][0][1] and "super_twisting" in run.refused[0][2][0][1]
    assert run.after_refusals["law"] == "super_twisting"
    assert run.after_refusals["surface"] == "s2"
    assert run.after_refusals["lambda_per_s"] == 100.0
    assert run.after_refusals["super_twisting.k1"] > 0.0
    assert run.condition == [(True, "")]
    state = _state(run)
    before_switch = state["stamp_s"][:, 0] * 1e9 < run.switch_window_ns[0] - SAMPLE_IN_FLIGHT_NS
    assert np.all(state["law_switches"][before_switch, 0] == 0.0)


def test_law_switch_shows_when_it_was_made_without_a_command_jump(run: Run) -> None:
    from smc_control.laws import LAWS

    assert run.switch_result == [(True, "")]
    state = _state(run)
    idx = state["law_index"][:, 0]
    changes = np.nonzero(np.diff(idx))[0]
    assert len(changes) == 1
    k = int(changes[0]) + 1
    assert list(LAWS)[int(idx[0])] == "super_twisting" and list(LAWS)[int(idx[k])] == SWITCH_TO
    # the first sample under the new law came while the service call was in progress (or the tick after it;
    # or it was stamped by the plant just before the call and reached the controller after the switch)
    t_switch = state["stamp_s"][k, 0] * 1e9
    lo, hi = run.switch_window_ns
    assert lo - SAMPLE_IN_FLIGHT_NS <= t_switch <= hi + 25e6
    # bumpless: the first command of the new law is the last one of the old law
    u = state["law_command"][:, 0]
    assert u[k] == pytest.approx(u[k - 1], abs=1e-9)
    typical = np.median(np.abs(np.diff(u[max(0, k - 300) : k])))
    assert abs(u[k] - u[k - 1]) <= typical + 1e-9
    # the parameter change is in the bag too, with its time
    events = [(t_ns, m) for t_ns, m in bags.read_messages(run.bag, "/parameter_events")
              if m.node == "/controller" and any(p.name == "law" for p in m.changed_parameters)]
    assert len(events) == 1 and lo - 5e6 <= events[0][0] <= hi + 50e6


def test_stopping_the_controller_trips_the_watchdog_within_the_timeout(run: Run) -> None:
    # (a loaded machine may starve the loop for longer than the timeout earlier on: only the trip that follows
    # the stop is this test's)
    records = [r for _, r in bags.read_records(run.bag, topics.PLANT_DIAGNOSTICS)]
    trips = [r for r in records if r["event"][0] == DIAGNOSTIC_EVENTS["watchdog_tripped"]
             and r["stamp_s"][0] * 1e9 > run.stop_ns]
    assert len(trips) == 1
    trip = trips[0]
    stamp_ns = round(trip["stamp_s"][0] * 1e9)
    age = float(trip["command_age_s"][0])
    assert trip["watchdog_active"][0] == 1.0 and trip["applied_input"][0] == 0.0
    # it tripped at the first plant tick after the timeout: the tick before was still within it
    js = bags.read_joint_states(run.bag)
    k = int(np.argmin(np.abs(js.t_stamp_ns - stamp_ns)))
    assert abs(js.t_stamp_ns[k] - stamp_ns) < 1e4
    previous_age = age - (js.t_stamp_ns[k] - js.t_stamp_ns[k - 1]) * 1e-9
    assert age > TIMEOUT_S >= previous_age - 1e-6
    # and no command reached the bag after the trip
    cmds = bags.read_float_arrays(run.bag, topics.CONTROLLER_COMMANDS)
    assert cmds.t_recv_ns[-1] < stamp_ns


def test_smc_run_records_a_whole_bag_and_prints_metrics(shared_smc_run: dict[str, Any]) -> None:
    """``smc run`` with every name given and a ``--param`` (conftest.py's shared run, 2 s): exit 0, timing and
    metrics printed and in metrics.json, the bag whole from the pre-roll to the end, the value in params.yaml and
    in force in the controller."""
    from conftest import SHARED_RUN_K2

    bag, done = shared_smc_run["bag"], shared_smc_run["done"]
    assert done.returncode == 0, done.stdout + done.stderr
    assert "rms_error_rad" in done.stdout and "mean rate" in done.stdout
    assert bags.check_bag(bag, [topics.JOINT_STATES]).ok
    summary = json.loads((shared_smc_run["run_dir"] / "metrics.json").read_text())
    assert summary["law"] == "super_twisting" and summary["metrics"]["samples"] > 0
    state = results.read_state(bag)
    t = state["t_s"][:, 0]
    assert t.min() < 0.0 and t.max() >= 2.0  # the pre-roll and the whole duration are in the bag
    params = (shared_smc_run["run_dir"] / "params.yaml").read_text()
    assert f"super_twisting.k2: {SHARED_RUN_K2}" in params
    # --param wins over the user's parameters file (which sets k2 = 9000)
    assert np.all(state["gain:k2"] == SHARED_RUN_K2), np.unique(state["gain:k2"])


def test_smc_run_refuses_unknown_names_without_starting_anything(tmp_path: Path) -> None:
    for args, pattern in [(["--law", "nope"], "accepted: "), (["--param", "controller.nope=1"], "no parameter"),
                          (["--param", "plant.temperature_c=900"], "outside its range")]:
        done = smc_in_process("run", "--bag", str(tmp_path / "b"), *args)
        assert done.returncode == 2, done.stderr
        assert pattern in done.stderr and "Traceback" not in done.stderr
        assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT, signal.SIGHUP])
def test_a_node_stops_cleanly_on_sigterm_sigint_and_sighup(sig: int, fresh_domain_id: int) -> None:
    with reaped(subprocess.Popen([sys.executable, "-m", "smc_plant_sim.nodes.plant_node"], stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True)) as proc:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # the start-up log line: the node is spinning
        assert "plant egr at 1000 Hz" in line, line
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=20)
    assert proc.returncode == 0, out
    assert "Traceback" not in out and "Exception" not in out


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_while_a_node_still_imports_ends_it_quietly(sig: int, fresh_domain_id: int) -> None:
    """``ros2 launch`` shutting down during start-up, or Ctrl-C right after ``ros2 run``: the executable (the one
    ``ros2 run`` starts, from setup.py's console_scripts) gets the signal while it imports its modules (about 1 to 2
    s for the controller, most of it the compiled kernels): exit 0, no traceback (SIGINT gave a KeyboardInterrupt
    traceback from inside an import, SIGTERM exit -15)."""
    exe = Path(sys.executable).parents[1] / "lib" / "smc_control" / "controller"
    with reaped(subprocess.Popen([str(exe)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)) as proc:
        deadline = time.monotonic() + 60.0
        while not _catches(proc.pid, signal.SIGTERM):  # the executable's stop handler is set (Python's is not)
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()[0]
            time.sleep(0.002)
        maps = Path(f"/proc/{proc.pid}/maps").read_text()
        proc.send_signal(sig)
        out, _ = proc.communicate(timeout=30)
    assert "numba" not in maps  # the signal came during the imports: the kernels' numba not loaded yet
    assert proc.returncode == 0, out
    assert "Traceback" not in out and "KeyboardInterrupt" not in out, out


def _catches(pid: int, sig: int) -> bool:
    """Whether process ``pid`` has a handler for ``sig`` (the SigCgt mask of /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    return False


def test_a_node_refuses_a_bad_start_up_parameter_with_exit_code_2(fresh_domain_id: int) -> None:
    done = subprocess.run([sys.executable, "-m", "smc_control.nodes.controller_node", "--ros-args",
                           "-p", "surface:=s7"], capture_output=True, text=True, timeout=60, check=False)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "surface = 's7': accepted values are s1, s2" in done.stderr
    assert "Traceback" not in done.stderr
