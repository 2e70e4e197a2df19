"""Fresh commands only, after a stall and under a flood (issue 11), with real node processes.

* The plant refuses a command answering a sample older than ``max_command_age_s`` (the sample's stamp is the
  command layout's second dimension, ``stamp_ns=...``), counts it (``commands:stale``, ``commands_stale``) and
  never applies it; a fresh one and a plain array (no stamp: it ages from its arrival) are applied.
* ``smc run --fault controller:stop:D@T`` (SIGSTOP, SIGCONT D s later) for D = 0.8 and 2 s: the first command
  the controller sends for a sample taken after the stop began answers a sample taken after the stall ended,
  from a law started afresh (its differentiator's velocity estimate is exactly 0 and it steps with the nominal
  period); the plant applies no command answering a sample older than ``max_command_age_s``.
* A flood of NaN commands, then of valid ones, on the plant's command input from another process: the plant
  keeps ticking, refuses the NaN ones it reads, counts the ones it did not read (superseded) and never applies a
  NaN. Its rate under a flood is a benchmark (bench/command_flood.py), not asserted here.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smc_control import bags
from smc_control.analysis.fault_report import read_fault_records
from smc_control.runtime import results
from smc_control.runtime.monitor import _Monitor
from smc_control.runtime.processes import start_node, stop_processes
from smc_control.runtime.spec import unavailable_reason
from smc_msgs_py import qos, topics
from smc_msgs_py.layouts import COMMAND_STAMP_PREFIX

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

PERIOD_S = 1.0e-3
STOPS = ((0.8, 1.0), (2.0, 3.0))
"""(duration, experiment time) of each SIGSTOP of the controller in the stall run."""
IN_FLIGHT_NS = 50_000_000
"""A sample stamped up to this long after the stop's recorded time may be the one the SIGSTOP caught half-way
(the time is taken just before the signal is sent; delivery takes a moment on a loaded machine)."""


def _collect(mon: Any, msg_type: Any, topic: str, qos_profile: Any) -> list[Any]:
    out: list[Any] = []
    mon.node.create_subscription(msg_type, topic, out.append, qos_profile)
    return out


def _spin_until(mon: Any, done: Any, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not done():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        mon.spin(0.05)


def _last(records: list[Any]) -> dict[str, float]:
    from smc_msgs_py.conversions import read_record

    return {k: float(v[0]) for k, v in read_record(records[-1]).items() if len(v)}


def test_commands_answering_an_old_sample_are_refused_and_counted(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for a controller whose commands reach the plant late (a stalled process, a queue): 6 V commands
    answering samples 1 s old, then fresh ones, then plain arrays. ``max_command_age_s`` is 0.25 s here, so that
    a fresh command from this test process (which answers the last sample it received) is fresh on a loaded
    machine too."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from smc_msgs_py.conversions import make_command_msg, set_float_data, stamp_ns

    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=tmp_path, domain_id=fresh_domain_id,
                       extra_args=["-p", "max_command_age_s:=0.25", "-p", "command_timeout_s:=1.0"])
    mon = _Monitor(fresh_domain_id)
    try:
        states = _collect(mon, JointState, topics.JOINT_STATES, qos.LOOP_READ)
        diags = _collect(mon, Float64MultiArray, topics.PLANT_DIAGNOSTICS, qos.RECORD)
        faults = _collect(mon, Float64MultiArray, "/plant/input_faults", qos.RECORD)
        pub = mon.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        _spin_until(mon, lambda: pub.get_subscription_count() > 0 and states and diags and faults, 60.0,
                    "the plant")
        mon.spin(0.3)

        def send(age_s: float | None, volts: float, n: int) -> None:
            for _ in range(n):
                t = stamp_ns(states[-1].header.stamp)
                msg = make_command_msg("voltage", 1, None if age_s is None else t - round(age_s * 1e9))
                set_float_data(msg, [volts])
                pub.publish(msg)
                mon.spin(0.01)

        send(1.0, 6.0, 100)
        mon.spin(0.3)
        n_old = len(states)
        stale, counts = _last(diags), _last(faults)
        assert counts["commands:stale"] >= 20, counts  # best effort, depth 1: not every one reaches the plant
        assert stale["commands_stale"] == counts["commands:stale"]
        assert stale["commands_accepted"] == 0.0 and stale["watchdog_active"] == 1.0, stale
        assert all(s.position[0] == 0.0 for s in states), "a command answering an old sample was applied"

        send(0.0, 6.0, 50)
        mon.spin(0.3)
        fresh = _last(diags)
        print(f"fresh: accepted {fresh['commands_accepted']:.0f}, stale {fresh['commands_stale']:.0f}")
        assert fresh["commands_accepted"] >= 5 and fresh["commands_stale"] == stale["commands_stale"], fresh
        assert max(s.position[0] for s in states[n_old:]) > 0.05  # 6 V opened the valve
        ages = [_last([d]).get("window_max_command_age_s", np.nan) for d in diags]
        assert np.nanmax(ages) <= 0.25, ages

        accepted = fresh["commands_accepted"]
        send(None, 1.0, 30)  # a plain array: no stamp, fresh at its arrival
        mon.spin(0.3)
        plain = _last(diags)
        assert plain["commands_accepted"] >= accepted + 5 and plain["commands_stale"] == stale["commands_stale"]
        assert plain["commands_rejected"] == 0.0, plain
        print(f"stale commands refused: {stale['commands_stale']:.0f}; fresh and plain accepted: "
              f"{plain['commands_accepted']:.0f}; oldest accepted {np.nanmax(ages) * 1e3:.1f} ms")
    finally:
        mon.close()
        stop_processes([plant])


@pytest.fixture(scope="module")
def stall_run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[dict[str, Any]]:
    tmp = tmp_path_factory.mktemp("stall")
    bag = tmp / "bag"
    cmd = [sys.executable, "-m", "smc_control.cli", "run", "--duration", "6", "--bag", str(bag),
           "--start-delay", "0.3", "--domain-id", str(module_domain_id), "--param", "plant.command_timeout_s=0.05"]
    for d, t in STOPS:
        cmd += ["--fault", f"controller:stop:{d:g}@{t:g}"]
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=240, check=False)
    yield {"bag": bag, "run": run}


def _commands(bag: Path) -> tuple[np.ndarray, np.ndarray]:
    """(recorder receive time, stamp of the sample answered; -1 when none) of every command in the bag (ns)."""
    recv, stamp = [], []
    for t_ns, msg in bags.read_messages(bag, topics.CONTROLLER_COMMANDS):
        labels = [d.label for d in msg.layout.dim]
        s = [int(x[len(COMMAND_STAMP_PREFIX):]) for x in labels[1:] if x.startswith(COMMAND_STAMP_PREFIX)]
        recv.append(t_ns)
        stamp.append(s[0] if s else -1)
    return np.asarray(recv, np.int64), np.asarray(stamp, np.int64)


def test_after_a_stall_the_controller_starts_afresh_on_a_fresh_sample(stall_run: dict[str, Any]) -> None:
    run = stall_run["run"]
    assert run.returncode == 0, run.stdout + run.stderr
    bag = stall_run["bag"]
    steps = {(r["fault"], r["phase"]): int(r["wall_ns"]) for r in read_fault_records(bag)}
    state = results.read_state(bag)
    stamp = np.round(state["stamp_s"][:, 0] * 1e9).astype(np.int64)
    cmd_recv, cmd_stamp = _commands(bag)
    assert np.all(cmd_stamp > 0), "every command of the controller names the sample it answers"
    for d, t in STOPS:
        name = f"controller:stop:{d:g}@{t:g}"
        stop_ns, cont_ns = steps[(name, "inject")], steps[(name, "continue")]
        # records sent after the SIGCONT: at most one for a sample near the stop (the step the signal stopped
        # half-way; the fault's time is taken just before the signal is sent, so that sample may be a few ms
        # younger), then every one answers a sample taken after the stall (none queued during it)
        after = np.nonzero(state.t_recv_ns > cont_ns)[0]
        in_flight = stamp[after] <= stop_ns + IN_FLIGHT_NS
        late, new = after[in_flight], after[~in_flight]
        assert late.size <= 1, (name, (stamp[late] - stop_ns) * 1e-6)
        assert new.size > 100, name
        first = int(new[0])
        print(f"{name}: first record after the stall answers a sample {(stamp[first] - cont_ns) * 1e-6:+.1f} ms "
              f"from the SIGCONT; velocity estimate {state['velocity_estimate_rad_s'][first, 0]!r}, dt "
              f"{state['dt_s'][first, 0] * 1e3:.3f} ms; {late.size} record(s) of the step in flight at the stop")
        assert stamp[new].min() >= cont_ns - 10_000_000, (name, (stamp[new].min() - cont_ns) * 1e-6)
        # a law started afresh: the differentiator starts at the measurement with zero derivatives, and steps
        # with the nominal period (a law going on from its state before the stall would estimate a velocity)
        assert state["velocity_estimate_rad_s"][first, 0] == 0.0, name
        assert state["dt_s"][first, 0] == pytest.approx(PERIOD_S), name
        # the same from the commands themselves (their stamps): none answers a sample taken during the stall
        cmds = (cmd_recv > cont_ns) & (cmd_stamp > stop_ns + IN_FLIGHT_NS)
        assert cmds.any() and cmd_stamp[cmds].min() >= cont_ns - 10_000_000, name
    # the plant applied none answering a sample older than its max_command_age_s
    diag = results.diagnostics(bag)
    ages = diag["window_max_command_age_s"][:, 0]
    limit = float(diag["max_command_age_s"][0, 0])
    assert np.nanmax(ages) <= limit, (np.nanmax(ages), limit)
    print(f"plant: oldest sample an applied command answered {np.nanmax(ages) * 1e3:.2f} ms (limit "
          f"{limit * 1e3:g} ms); stale commands refused: {diag['commands_stale'][-1, 0]:.0f}")


FLOODER = """
import math, sys, time
import rclpy
from rclpy.node import Node
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray
from smc_msgs_py import qos
from smc_msgs_py.conversions import make_command_msg, set_float_data
rclpy.init()
node = Node("flooder")
pub = node.create_publisher(Float64MultiArray, "/controller/commands", qos.PUBLISH)
msg = make_command_msg("voltage", 1)
set_float_data(msg, [float(sys.argv[1])])
wire = serialize_message(msg)
deadline = time.monotonic() + 30.0
while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
    time.sleep(0.01)
sent, t0 = 0, time.monotonic()
while time.monotonic() - t0 < float(sys.argv[2]):
    for _ in range(100):
        pub.publish(wire)
    sent += 100
print(sent, flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def _flood(mon: Any, value: str, seconds: float) -> int:
    """Flood the plant's command input from another process for ``seconds`` (this one keeps reading the plant);
    the number of messages sent."""
    flooder = subprocess.Popen([sys.executable, "-c", FLOODER, value, str(seconds)], stdout=subprocess.PIPE,
                               text=True)
    _spin_until(mon, lambda: flooder.poll() is not None, 120.0, "the flood")
    assert flooder.returncode == 0
    return int(flooder.communicate()[0].split()[-1])


def test_a_flood_on_the_command_input_is_refused_and_counted_and_the_plant_keeps_ticking(
        tmp_path: Path, fresh_domain_id: int) -> None:
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=tmp_path, domain_id=fresh_domain_id)
    mon = _Monitor(fresh_domain_id)
    try:
        states = _collect(mon, JointState, topics.JOINT_STATES, qos.LOOP_READ)
        diags = _collect(mon, Float64MultiArray, topics.PLANT_DIAGNOSTICS, qos.RECORD)
        _spin_until(mon, lambda: states and diags, 60.0, "the plant")
        mon.spin(0.3)
        before = _last(diags)
        sent_nan = _flood(mon, "nan", 3.0)
        mon.spin(0.5)
        nan = _last(diags)
        assert plant.alive, plant.log_tail()
        read = nan["commands_rejected"] - before["commands_rejected"]
        skipped = nan["commands_superseded"] - before["commands_superseded"]
        print(f"NaN flood: {sent_nan} sent; the plant read {read:.0f} (refused), {skipped:.0f} superseded; steps "
              f"{before['steps']:.0f} -> {nan['steps']:.0f}")
        assert read >= 1 and skipped >= 1 and read + skipped <= sent_nan
        assert nan["commands_accepted"] == 0.0 and nan["watchdog_active"] == 1.0
        assert nan["steps"] > before["steps"] + 100  # it kept ticking (how fast: bench/command_flood.py)
        assert all(s.position[0] == 0.0 for s in states)  # never a NaN applied: the valve stayed closed
        sent_ok = _flood(mon, "0.5", 2.0)
        mon.spin(0.5)
        ok = _last(diags)
        accepted = ok["commands_accepted"]
        skipped_ok = ok["commands_superseded"] - nan["commands_superseded"]
        print(f"valid flood: {sent_ok} sent; accepted {accepted:.0f}, superseded {skipped_ok:.0f}")
        assert accepted >= 1 and skipped_ok >= 1 and accepted + skipped_ok <= sent_ok
        assert ok["commands_rejected"] == nan["commands_rejected"]
        assert ok["steps"] > nan["steps"] + 100
    finally:
        mon.close()
        stop_processes([plant])
