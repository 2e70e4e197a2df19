"""A good citizen of a ROS 2 graph (issue 10): relative names, namespaces, benches side by side.

Real processes, real DDS. The ``ros2`` command each test stands for is named in its docstring.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from smc_control import bags
from smc_control.analysis.align import load_run
from smc_control.runtime.processes import start_node, stop_processes
from smc_msgs_py import topics

DURATION_S = "4"
SMC = [sys.executable, "-m", "smc_control.cli"]


def _run_args(bag: Path, domain: int, namespace: str, *more: str) -> list[str]:
    return [*SMC, "run", "--duration", DURATION_S, "--bag", str(bag), "--start-delay", "0.3",
            "--domain-id", str(domain), "--namespace", namespace, *more]


def _rms(bag: Path, namespace: str | None = None) -> float:
    return float(load_run(bag, namespace=namespace, t_max_s=float(DURATION_S)).metrics()["rms_error_rad"])


@pytest.mark.parametrize("mode", ["lockstep", "real_time"])
def test_two_benches_in_namespaces_a_and_b_share_a_domain_without_mixing(tmp_path: Path, fresh_domain_id: int,
                                                                        mode: str) -> None:
    """Stands for two ``ros2 launch smc_control egr_benchmark.launch.py namespace:=a`` / ``namespace:=b`` on one
    ROS_DOMAIN_ID, then ``ros2 bag info`` of each bag: each holds only its bench's topics and one controller,
    and both track as well as a bench alone. Lockstep (each bench on its own /NS/clock): the RMS equals the lone
    run's within 10 % (deterministic: equal). Real time, the two benches share two loaded cores: both track,
    within 50 % of the lone run (measured here: 0.072 against 0.052 rad once, 0.056 and 0.054 against 0.052
    another time)."""
    more = ("--lockstep",) if mode == "lockstep" else ()
    tolerance = 0.10 if mode == "lockstep" else 0.50
    lone = tmp_path / "lone"
    done = subprocess.run(_run_args(lone, fresh_domain_id, "solo", *more), capture_output=True, text=True, timeout=180,
                          check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    rms_lone = _rms(lone)
    runs = {ns: subprocess.Popen(_run_args(tmp_path / ns, fresh_domain_id, ns, *more), stdout=subprocess.PIPE,
                                 stderr=subprocess.STDOUT, text=True) for ns in ("a", "b")}
    try:
        outs = {ns: p.communicate(timeout=240)[0] for ns, p in runs.items()}
    finally:
        for p in runs.values():
            if p.poll() is None:
                p.kill()
    for ns, p in runs.items():
        assert p.returncode == 0, outs[ns]
    for ns in ("a", "b"):
        bag = tmp_path / ns
        present = bags.list_topics(bag)
        assert all(t.startswith(f"/{ns}/") or t == "/parameter_events" for t in present), sorted(present)
        assert {topics.in_namespace(t, ns) for t in topics.EXPERIMENT_TOPICS} <= set(present)
        # the shared /parameter_events: only this bench's nodes' events (the origin set on its reference)
        nodes = {str(msg.node) for _, msg in bags.read_messages(bag, "/parameter_events")}
        assert f"/{ns}/reference" in nodes and all(n.startswith(f"/{ns}/") for n in nodes), nodes
        # one controller: one publisher of the commands when the recorder subscribed
        assert len(bags.offered_qos(bag)[f"/{ns}/controller/commands"]) == 1
        run = load_run(bag, t_max_s=float(DURATION_S))  # refuses two origins or two controllers
        stamps = run.stamp_ns
        assert np.all(np.diff(stamps) > 0)
        rms = _rms(bag)
        print(f"{mode}: bench {ns} RMS {rms:.5f} rad, lone {rms_lone:.5f} rad")
        assert abs(rms - rms_lone) <= tolerance * rms_lone, (ns, rms, rms_lone)


def test_a_bench_moved_with_ros_args_ns_closes_its_loop(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 run smc_plant_sim plant --ros-args -r __ns:=/x`` (and the same for ``controller`` and
    ``reference``), then ``ros2 topic echo /x/controller/state`` and ``/x/plant/diagnostics``."""
    from smc_control.runtime.experiment import _Monitor
    from smc_msgs_py import qos
    from smc_msgs_py.conversions import read_record

    ns_args = ["-r", "__ns:=/x"]
    procs = [start_node(name, module, run_dir=tmp_path / name, domain_id=fresh_domain_id, extra_args=ns_args)
             for name, module in (("plant", "smc_plant_sim.nodes.plant_node"),
                                  ("controller", "smc_control.nodes.controller_node"),
                                  ("reference", "smc_plant_sim.nodes.reference_node"))]
    mon = _Monitor(fresh_domain_id, namespace="/x")
    records: list[dict[str, Any]] = []
    diags: list[dict[str, Any]] = []
    from std_msgs.msg import Float64MultiArray

    mon.node.create_subscription(Float64MultiArray, "/x/controller/state",
                                 lambda m: records.append(read_record(m)), qos.RECORD)
    mon.node.create_subscription(Float64MultiArray, "/x/plant/diagnostics",
                                 lambda m: diags.append(read_record(m)), qos.RECORD)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline:
            mon.spin(0.2)
            t = [float(r["t_s"][0]) for r in records]
            if t and max(t) > 2.0:
                break
        names = {fqn for fqn in mon.nodes_in_namespace()}
        assert {"/x/plant", "/x/controller", "/x/reference"} <= names
        assert records, "no /x/controller/state"
        late = [r for r in records if float(r["t_s"][0]) > 1.0]
        assert late, "the experiment time never passed 1 s"
        ref = np.array([float(r["reference_rad"][0]) for r in late])
        pos = np.array([float(r["position_rad"][0]) for r in late])
        # the valve follows the reference (it moves with it), not resting at its stop
        assert np.ptp(ref) > 0.1 and np.ptp(pos) > 0.5 * np.ptp(ref), (np.ptp(ref), np.ptp(pos))
        assert np.corrcoef(ref, pos)[0, 1] > 0.8
        last = diags[-1]
        assert last["commands_accepted"][0] > 1000 and last["watchdog_active"][0] == 0.0
        # nothing of the bench is left in the root namespace
        assert not [t for t, _ in mon.node.get_topic_names_and_types()
                    if t in (topics.JOINT_STATES, topics.CONTROLLER_COMMANDS, topics.REFERENCE)]
    finally:
        mon.close()
        stop_processes(procs)


def _collect(mon: Any, msg_type: Any, topic: str, qos_profile: Any) -> list[Any]:
    out: list[Any] = []
    mon.node.create_subscription(msg_type, topic, out.append, qos_profile)
    return out


def test_a_plain_array_at_1_8_v_moves_the_egr_plant_to_its_constant_voltage_balance(
        tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 topic pub -r 100 /controller/commands std_msgs/msg/Float64MultiArray '{data: [1.8]}'``
    to a plant alone (what rqt or a ros2_control forward command controller sends: no layout).

    The balance, from the model (docs/egr_plant.md): at rest the back-EMF is zero, so the motor torque is
    K_a V / R with K_a = K_em r; it holds the spring K_spr theta, the pre-compression T_pc and the friction
    T_f. The valve opened from its closed stop and came to rest after sliding, so the friction that holds it
    opposes the opening and lies between the Coulomb level T_c and the breakaway level T_s:
    theta in [(K_a V/R - T_pc - T_s)/K_spr, (K_a V/R - T_pc - T_c)/K_spr]."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime.experiment import _Monitor
    from smc_msgs_py import qos
    from smc_msgs_py.conversions import read_record
    from smc_plant_sim.plants.egr import EgrParams

    p = EgrParams()
    volts = 1.8
    torque = p.k_em_nm_per_a * p.gear_ratio * volts / p.resistance_20c_ohm
    lo = (torque - p.precompression_nm - p.static_friction_nm) / p.spring_nm_per_rad
    hi = (torque - p.precompression_nm - p.coulomb_friction_nm) / p.spring_nm_per_rad
    assert 0.3 < lo < hi < p.travel_max_rad  # a balance inside the travel, far from the closed stop
    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=tmp_path, domain_id=fresh_domain_id)
    mon = _Monitor(fresh_domain_id)
    try:
        states = _collect(mon, JointState, topics.JOINT_STATES, qos.LOOP_READ)
        diags = _collect(mon, Float64MultiArray, topics.PLANT_DIAGNOSTICS, qos.RECORD)
        pub = mon.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        plain = Float64MultiArray()
        plain.data = [volts]
        deadline = time.monotonic() + 60.0
        while pub.get_subscription_count() == 0 or not states:
            assert time.monotonic() < deadline, "the plant never came up"
            mon.spin(0.05)
        mon.node.create_timer(0.01, lambda: pub.publish(plain))
        mon.spin(7.0)
        last = states[-1]
        assert lo <= last.position[0] <= hi, (lo, last.position[0], hi)
        assert abs(last.velocity[0]) < 1e-3 and last.effort[0] > 0.0
        rec = read_record(diags[-1])
        assert rec["commands_accepted"][0] > 500 and rec["commands_rejected"][0] == 0
        assert rec["watchdog_active"][0] == 0.0 and rec["applied_input"][0] == volts
    finally:
        mon.close()
        stop_processes([plant])
