"""A good citizen of a ROS 2 graph (issue 10): relative names, namespaces, benches side by side.

Real processes, real DDS. The ``ros2`` command each test stands for is named in its docstring.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from conftest import skip_unless_real_time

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
    run's within 10 % (deterministic: equal). Real time, every bench composed (``--composed``: one process, about
    0.8 of a core, docs/timing.md; two benches of four processes each need more than the machine's two cores):
    both track within 10 % of the lone run."""
    more = ("--lockstep",) if mode == "lockstep" else ("--composed",)
    tolerance = 0.10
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
    load_after = os.getloadavg()[0]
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
        if mode != "lockstep":
            skip_unless_real_time(bag, load_after, f"bench {ns} RMS {rms:.5f} against {rms_lone:.5f} rad alone",
                                  namespace=ns, benches=2)
        assert abs(rms - rms_lone) <= tolerance * rms_lone, (ns, rms, rms_lone)


BENCH_CASES = {
    # -r __ns:=/x on every node
    "namespace": ({"plant": ["-r", "__ns:=/x"], "controller": ["-r", "__ns:=/x"], "reference": ["-r", "__ns:=/x"]},
                  "/x", "/x/controller/state", "/x/plant/diagnostics"),
    # the controller renamed, the plant pointed at it by its command_topic parameter
    "renamed_controller": ({"plant": ["-p", "command_topic:=st_ctrl/commands"], "controller": ["-r", "__node:=st_ctrl"],
                            "reference": []}, "/", "/st_ctrl/state", "/plant/diagnostics"),
}


@pytest.mark.parametrize("case", sorted(BENCH_CASES))
def test_a_bench_moved_or_renamed_with_ros_args_closes_its_loop(tmp_path: Path, fresh_domain_id: int,
                                                                case: str) -> None:
    """Stands for ``ros2 run smc_plant_sim plant --ros-args -r __ns:=/x`` (and the same for ``controller`` and
    ``reference``), or ``ros2 run smc_control controller --ros-args -r __node:=st_ctrl`` with
    ``ros2 run smc_plant_sim plant --ros-args -p command_topic:=st_ctrl/commands``, then ``ros2 topic echo``
    of the controller's ``~/state`` and the plant's ``~/diagnostics``: the valve follows the reference."""
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime.monitor import _Monitor
    from smc_msgs_py import qos
    from smc_msgs_py.conversions import read_record

    args, ns, state_topic, diag_topic = BENCH_CASES[case]
    modules = {"plant": "smc_plant_sim.nodes.plant_node", "controller": "smc_control.nodes.controller_node",
               "reference": "smc_plant_sim.nodes.reference_node"}
    procs = [start_node(name, module, run_dir=tmp_path / name, domain_id=fresh_domain_id, extra_args=args[name])
             for name, module in modules.items()]
    mon = _Monitor(fresh_domain_id, namespace=ns)
    records: list[dict[str, Any]] = []
    diags: list[dict[str, Any]] = []
    mon.node.create_subscription(Float64MultiArray, state_topic, lambda m: records.append(read_record(m)),
                                 qos.RECORD)
    mon.node.create_subscription(Float64MultiArray, diag_topic, lambda m: diags.append(read_record(m)), qos.RECORD)
    try:
        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline:
            mon.spin(0.2)
            t = [float(r["t_s"][0]) for r in records]
            if t and max(t) > 3.0:  # past two of the benchmark's steps (1.5 s and 2.5 s)
                break
        assert records, f"no {state_topic}"
        late = [r for r in records if float(r["t_s"][0]) > 1.0]
        assert late, "the experiment time never passed 1 s"
        ref = np.array([float(r["reference_rad"][0]) for r in late])
        pos = np.array([float(r["position_rad"][0]) for r in late])
        # the valve follows the reference (it moves with it), not resting at its stop
        assert np.ptp(ref) > 0.1 and np.ptp(pos) > 0.5 * np.ptp(ref), (np.ptp(ref), np.ptp(pos))
        last = diags[-1]
        # the plant takes the renamed controller's commands (a few hundred at least: DDS may match them late)
        assert last["commands_accepted"][0] > 300 and last["watchdog_active"][0] == 0.0
        # and applies exactly what that controller sent (the wiring, not the tracking quality, which a loaded
        # machine spoils with a process per node: docs/timing.md)
        sent = {float(r["command"][0]) for r in records}
        applied = [float(d["applied_input"][0]) for d in diags if d["watchdog_active"][0] == 0.0]
        # (the last two records left out: their commands' records may still be on their way to this monitor)
        assert len(applied) >= 6 and all(u in sent for u in applied[-6:-2]), (applied[-6:], len(sent))
        if ns != "/":
            assert {"/x/plant", "/x/controller", "/x/reference"} <= set(mon.nodes_in_namespace())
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


def _wait_for_plant(mon: Any, pub: Any, *received: list[Any]) -> None:
    """Spin until the plant subscribed to ``pub`` and each of ``received`` got a message."""
    deadline = time.monotonic() + 60.0
    while pub.get_subscription_count() == 0 or not all(received):
        assert time.monotonic() < deadline, "the plant never came up"
        mon.spin(0.05)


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

    from smc_control.runtime.monitor import _Monitor
    from smc_msgs_py import qos
    from smc_msgs_py.conversions import read_record
    from smc_plant_sim.plants.egr import EgrParams

    p = EgrParams()
    volts = 1.8
    torque = p.k_em_nm_per_a * p.gear_ratio * volts / p.resistance_20c_ohm
    lo = (torque - p.precompression_nm - p.static_friction_nm) / p.spring_nm_per_rad
    hi = (torque - p.precompression_nm - p.coulomb_friction_nm) / p.spring_nm_per_rad
    assert 0.3 < lo < hi < p.travel_max_rad  # a balance inside the travel, far from the closed stop
    # the watchdog at its longest (1 s): this test publishes from a Python timer, which a loaded machine can hold
    # up for longer than the default timeout, and a trip would let the valve slide
    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=tmp_path, domain_id=fresh_domain_id,
                       extra_args=["-p", "command_timeout_s:=1.0"])
    mon = _Monitor(fresh_domain_id)
    try:
        states = _collect(mon, JointState, topics.JOINT_STATES, qos.LOOP_READ)
        diags = _collect(mon, Float64MultiArray, topics.PLANT_DIAGNOSTICS, qos.RECORD)
        pub = mon.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        plain = Float64MultiArray()
        plain.data = [volts]
        _wait_for_plant(mon, pub, states)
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


def test_a_second_controller_on_one_plant_is_detected_and_made_safe(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 topic pub -r 1000 /controller/commands std_msgs/msg/Float64MultiArray '{data: [-3.0]}'``
    beside a plant driven at +3 V (issue 11's case: both were applied), then ``ros2 topic echo
    /plant/diagnostics`` and ``/plant/input_faults``: the plant applies its safe input while two publishers
    exist, counts the refused commands, and takes commands again once one is left."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from smc_control.runtime.monitor import _Monitor
    from smc_msgs_py import qos
    from smc_msgs_py.conversions import read_record

    # the watchdog at its longest (1 s), as above: the safe output seen here must come from the second source
    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=tmp_path, domain_id=fresh_domain_id,
                       extra_args=["-p", "command_timeout_s:=1.0"])
    mon = _Monitor(fresh_domain_id)
    try:
        states = _collect(mon, JointState, topics.JOINT_STATES, qos.LOOP_READ)
        diags = _collect(mon, Float64MultiArray, topics.PLANT_DIAGNOSTICS, qos.RECORD)
        faults = _collect(mon, Float64MultiArray, "/plant/input_faults", qos.RECORD)
        first = mon.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        plus, minus = Float64MultiArray(), Float64MultiArray()
        plus.data, minus.data = [3.0], [-3.0]
        _wait_for_plant(mon, first, states)
        mon.node.create_timer(0.001, lambda: first.publish(plus))
        mon.spin(1.0)
        rec = read_record(diags[-1])
        assert rec["applied_input"][0] == 3.0 and rec["command_sources"][0] == 1.0
        # a second node publishes on the same input
        other = _Monitor(fresh_domain_id)
        second = other.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        other.node.create_timer(0.001, lambda: second.publish(minus))

        def made_safe() -> bool:  # three periodic records in a row: two sources, the safe input applied
            last = [read_record(m) for m in diags[-3:]]
            return len(last) == 3 and all(r["command_sources"][0] == 2.0 and r["applied_input"][0] == 0.0
                                          for r in last)

        deadline = time.monotonic() + 20.0  # the plant sees the second publisher after DDS discovery
        while not made_safe():
            assert time.monotonic() < deadline, [
                {k: read_record(m)[k][0] for k in ("command_sources", "applied_input", "watchdog_active")}
                for m in diags[-5:]]
            mon.spin(0.01)
            other.spin(0.01)
        assert any(read_record(m)["event"][0] == 3.0 for m in diags)  # the foreign_source event
        # the motor torque is the one of 0 V, K_a (0 - K_a w)/R (back-EMF only): neither +3 V nor -3 V is applied
        from smc_plant_sim.plants.egr import EgrParams

        p = EgrParams()
        k_a = p.k_em_nm_per_a * p.gear_ratio
        # (the samples of the plant's safe stretch: stamped after the first of the three safe records, since the
        # monitor's two readers need not deliver in step)
        t_safe_ns = round(float(read_record(diags[-3])["stamp_s"][0]) * 1e9)
        safe_states = [s for s in states if s.header.stamp.sec * 10**9 + s.header.stamp.nanosec >= t_safe_ns]
        assert len(safe_states) > 20
        for s in safe_states:
            assert abs(s.effort[0] + k_a * k_a * s.velocity[0] / p.resistance_20c_ohm) < 1e-6, (s.effort, s.velocity)
        # refused commands are counted (the count grows about 1000 a second while both publish; the counters come
        # with the periodic records, so wait for them)
        deadline = time.monotonic() + 10.0
        while read_record(faults[-1])["commands:foreign_source"][0] <= 100:
            assert time.monotonic() < deadline, read_record(faults[-1])["commands:foreign_source"]
            mon.spin(0.01)
            other.spin(0.01)
        log = (tmp_path / "logs" / "plant.log").read_text()
        assert "2 publishers on /controller/commands" in log
        # the second source leaves: control resumes with the one left
        other.close()

        def resumed() -> bool:
            rec = read_record(diags[-1])
            return bool(rec["command_sources"][0] == 1.0 and rec["applied_input"][0] == 3.0
                        and rec["watchdog_active"][0] == 0)

        deadline = time.monotonic() + 20.0  # the graph shows the publisher gone after DDS discovery
        while not resumed():
            assert time.monotonic() < deadline, read_record(diags[-1])
            mon.spin(0.1)
    finally:
        mon.close()
        stop_processes([plant])


def _merge(out: Path, parts: list[tuple[Path, str, int]]) -> Path:
    """One bag from several: each part's topics moved into a namespace ('/' keeps them) and its log times
    shifted by the given ns (what a recorder hearing two experiments on the same names would write)."""
    from rosbags.rosbag2 import Reader, Writer

    from smc_control.bags import jazzy_typestore

    ts = jazzy_typestore()
    with Writer(out, version=9) as w:
        conns: dict[tuple[str, str], Any] = {}
        for path, ns, shift in parts:
            with Reader(path) as r:
                for conn, t, data in r.messages():
                    topic = conn.topic if conn.topic == "/parameter_events" else topics.in_namespace(conn.topic, ns)
                    key = (topic, conn.msgtype)
                    if key not in conns:
                        conns[key] = w.add_connection(topic, conn.msgtype, typestore=ts)
                    w.write(conns[key], t + shift, data)
    return out


def test_smc_analyze_refuses_a_bag_of_two_experiments_unless_told_which(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch) -> None:
    """Stands for ``ros2 bag info`` showing two benches' topics in one bag, and for ``smc analyze`` of the bag
    issue 10 found (two origins, two controllers on one plant): exit 2 with the reason and the option that
    chooses (``--namespace``, ``--origin``, ``--law``); two experiments at the same time on the same topics cannot be
    told apart (exit 2 even with ``--origin``)."""
    import test_analysis  # the analysis tests' bag builder

    from smc_control.commands import analyze as analyze_cmd

    res = test_analysis.synthetic_result(duration_s=1.0)
    test_analysis.write_run_bag(tmp_path / "one", res)
    first = test_analysis.ORIGIN_NS
    # a second experiment 2.0005 s later (after the first one's end): its own origin
    monkeypatch.setattr(test_analysis, "ORIGIN_NS", first + 2_000_500_000)
    test_analysis.write_run_bag(tmp_path / "two", res)
    # a third 0.5 ms after the first: at the same time, its samples between the first one's
    monkeypatch.setattr(test_analysis, "ORIGIN_NS", first + 500_000)
    test_analysis.write_run_bag(tmp_path / "three", res)
    second = first + 2_000_500_000
    cases = {
        "benches": (_merge(tmp_path / "benches", [(tmp_path / "one", "a", 0), (tmp_path / "two", "b", 0)]),
                    "benches (namespaces /a, /b); choose one with --namespace", ["--namespace", "a"]),
        "origins": (_merge(tmp_path / "origins", [(tmp_path / "one", "/", 0), (tmp_path / "two", "/", 0)]),
                    f"2 experiment origins ({first} ns (1 s of previews), {second} ns (1 s of previews)): several "
                    "experiments were recorded one after another; choose one with --origin ORIGIN_NS",
                    ["--origin", str(second)]),
        "at once": (_merge(tmp_path / "at_once", [(tmp_path / "one", "/", 0), (tmp_path / "three", "/", 0)]),
                    f"those of {first} and {first + 500_000} ns ran at the same time", None),
        "controllers": (_merge(tmp_path / "controllers", [(tmp_path / "one", "/", 0), (tmp_path / "one", "/", 7)]),
                        "answered by 2 controllers", None),
    }
    for name, (bag, text, choose) in cases.items():
        assert analyze_cmd.main([str(bag)]) == 2, name
        err = capsys.readouterr().err
        assert text in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, (name, err)
        if choose:
            assert analyze_cmd.main([str(bag), *choose, "--json"]) == 0, capsys.readouterr().err
            capsys.readouterr()
    # --origin: an origin the bag does not hold, or one of two that ran at once, is refused naming the choices
    for bag, origin, text in [(cases["origins"][0], first + 1, f"--origin {first + 1}: bag"),
                              (cases["at once"][0], first, "ran at the same time")]:
        assert analyze_cmd.main([str(bag), "--origin", str(origin)]) == 2
        err = capsys.readouterr().err
        assert text in err and str(first) in err and len(err.strip().splitlines()) == 1, err
    alone = load_run(tmp_path / "one").metrics()
    assert load_run(cases["benches"][0], namespace="/a").metrics()["rms_error_rad"] == pytest.approx(
        alone["rms_error_rad"])
    # each origin of the sequential bag gives its own experiment whole: the lone run's samples and metrics
    for origin in (first, second):
        chosen = load_run(cases["origins"][0], origin=origin)
        assert chosen.stamp_ns[0] == origin and chosen.result.t_s.size == res.t_s.size
        assert chosen.metrics()["rms_error_rad"] == pytest.approx(alone["rms_error_rad"])
        np.testing.assert_array_equal(chosen.result.command, load_run(tmp_path / "one").result.command)
        assert chosen.timing["stale_command_fraction"] == alone["stale_command_fraction"]


def test_smc_analyze_origin_takes_one_of_two_runs_one_bag_recorded(tmp_path: Path, fresh_domain_id: int,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Stands for ``ros2 bag record -a`` left running over two ``smc run`` (one after the other, same namespace),
    then ``smc analyze`` of that bag: refused (exit 2) naming both origins and ``--origin``; ``--origin`` of each
    reads that run alone: only its samples, tracking as in the run's own bag (physics and counts, not rates)."""
    from rosbags.highlevel import AnyReader

    from smc_control.commands import analyze as analyze_cmd
    from smc_msgs_py.preview import read_preview

    duration = 1.5
    user_bag = tmp_path / "user_bag"
    recorder = start_node("user_bag", "smc_control.nodes.recorder_node", run_dir=tmp_path / "rec",
                          domain_id=fresh_domain_id,
                          extra_args=["-r", "__node:=user_bag", "-p", f"bag_path:={user_bag}",
                                      "-p", "discovery_period_s:=0.1"])
    origins: list[int] = []
    try:
        for k in (1, 2):
            done = subprocess.run([*SMC, "run", "--composed", "--duration", str(duration), "--start-delay", "0.5",
                                   "--bag", str(tmp_path / f"run{k}"), "--domain-id", str(fresh_domain_id),
                                   "--namespace", "lab"], capture_output=True, text=True, timeout=180, check=False)
            assert done.returncode == 0, done.stdout + done.stderr
            line = next(x for x in done.stdout.splitlines() if "experiment running (origin" in x)
            origins.append(int(line.split("origin ")[1].split()[0]))
    finally:
        stop_processes([recorder])
    with AnyReader([user_bag]) as reader:  # the bag reads back with rosbags: both runs' previews in it
        conns = [c for c in reader.connections if c.topic == "/lab/reference"]
        seen = {read_preview(reader.deserialize(raw, c.msgtype)).origin_ns for c, _, raw in reader.messages(conns)}
    assert seen == set(origins), (seen, origins)
    assert analyze_cmd.main([str(user_bag)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert all(str(o) in err for o in origins) and "--origin ORIGIN_NS" in err, err
    for k, origin in enumerate(origins, start=1):
        own = load_run(tmp_path / f"run{k}", t_max_s=duration)
        chosen = load_run(user_bag, origin=origin, t_max_s=duration)
        assert chosen.stamp_ns.min() >= origin and chosen.stamp_ns.max() <= origin + round(duration * 1e9)
        # the samples are this run's (the stamps its own recorder wrote), nearly all of them
        assert np.isin(chosen.stamp_ns, own.stamp_ns).mean() > 0.99
        assert chosen.stamp_ns.size > 0.9 * own.stamp_ns.size, (chosen.stamp_ns.size, own.stamp_ns.size)
        rms, rms_own = chosen.metrics()["rms_error_rad"], own.metrics()["rms_error_rad"]
        assert abs(rms - rms_own) <= 0.05 * rms_own, (k, rms, rms_own)
        assert analyze_cmd.main([str(user_bag), "--origin", str(origin), "--duration", str(duration)]) == 0
        capsys.readouterr()


def test_smc_run_refuses_a_namespace_where_an_experiment_runs(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 node list`` before starting: a second ``smc run`` into the namespace of a running one
    exits 2, naming the running nodes and suggesting --namespace or --domain-id, and starts nothing."""
    first = subprocess.Popen([*SMC, "run", "--duration", "30", "--bag", str(tmp_path / "first"), "--domain-id",
                              str(fresh_domain_id), "--namespace", "lab"], stdout=subprocess.PIPE,
                             stderr=subprocess.STDOUT, text=True)
    try:
        assert first.stdout is not None
        for line in first.stdout:
            if "experiment running" in line:
                break
        else:
            pytest.fail("the first run never started")
        done = subprocess.run([*SMC, "run", "--duration", "2", "--bag", str(tmp_path / "second"), "--domain-id",
                               str(fresh_domain_id), "--namespace", "lab"], capture_output=True, text=True,
                              timeout=120, check=False)
        assert done.returncode == 2, done.stdout + done.stderr
        err = done.stderr.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err, err
        assert "another experiment is running in namespace /lab" in err
        assert all(n in err for n in ("/lab/plant", "/lab/controller", "/lab/reference", "/lab/recorder")), err
        assert "--namespace" in err and "--domain-id" in err
        assert not (tmp_path / "second").exists()
        assert first.poll() is None  # the running experiment was left alone
    finally:
        first.send_signal(2)
        try:
            first.wait(60)
        except subprocess.TimeoutExpired:
            first.kill()


def test_plant_and_controller_publish_standard_diagnostics(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 topic echo /diagnostics`` (what rqt_robot_monitor reads) on a bench in namespace
    ``d``: a DiagnosticArray from ``/d/plant`` and ``/d/controller`` about once a second, with the rate, the
    stale fraction, the watchdog state and the fault counts; the plant's turns to WARN, watchdog tripped, when
    the controller is stopped."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from smc_control.runtime.monitor import _Monitor
    from smc_msgs_py import qos

    ns_args = ["-r", "__ns:=/d"]
    procs = {name: start_node(name, module, run_dir=tmp_path / name, domain_id=fresh_domain_id,
                              extra_args=ns_args)
             for name, module in (("plant", "smc_plant_sim.nodes.plant_node"),
                                  ("controller", "smc_control.nodes.controller_node"),
                                  ("reference", "smc_plant_sim.nodes.reference_node"))}
    mon = _Monitor(fresh_domain_id, namespace="/d")
    arrays: list[Any] = _collect(mon, DiagnosticArray, topics.DIAGNOSTICS, qos.RECORD)
    try:
        def statuses(name: str) -> list[tuple[int, Any]]:
            return [(a.header.stamp.sec * 10**9 + a.header.stamp.nanosec, s) for a in arrays for s in a.status
                    if s.name == name]

        def running(name: str) -> list[Any]:
            """Statuses of the closed loop: OK, or WARN for its share of stale steps only (machine-dependent:
            docs/timing.md), never a trip or an error."""
            return [s for _, s in statuses(name) if s.level == DiagnosticStatus.OK or (
                s.level == DiagnosticStatus.WARN and "without a fresh command" in s.message)]

        deadline = time.monotonic() + 90.0
        while time.monotonic() < deadline and not (len(running("/d/plant")) >= 2
                                                   and len(running("/d/controller")) >= 2):
            mon.spin(0.2)
        for name in ("/d/plant", "/d/controller"):
            seen = statuses(name)
            ok = running(name)
            assert len(ok) >= 2, (name, [(s.level, s.message) for _, s in seen])
            values = {kv.key: kv.value for kv in ok[-1].values}
            assert {"rate_hz", "stale_fraction", "faults_total"} <= set(values), values
            # a rate was measured (the 1 kHz loop; with a process per node under a load of 17 on 2 cores the plant
            # made 266 Hz here, so no lower bound of the machine's speed is asserted)
            assert 0.0 < float(values["rate_hz"]) < 1500.0, values
            assert 0.0 <= float(values["stale_fraction"]) <= 1.0
            periods = np.diff([t for t, _ in seen]) * 1e-9
            assert np.all((periods > 0.5) & (periods < 2.0)), periods  # about 1 Hz
            assert ok[-1].hardware_id == "egr"
        plant_values = {kv.key: kv.value for kv in [s for _, s in statuses("/d/plant")][-1].values}
        assert plant_values["watchdog"] == "released" and plant_values["command_sources"] == "1"
        stop_processes([procs["controller"]])
        n_before = len(statuses("/d/plant"))
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and len(statuses("/d/plant")) < n_before + 2:
            mon.spin(0.2)
        last = statuses("/d/plant")[-1][1]
        assert last.level == DiagnosticStatus.WARN and "watchdog tripped" in last.message, last
        assert {kv.key: kv.value for kv in last.values}["watchdog"] == "tripped"
    finally:
        mon.close()
        stop_processes(list(procs.values()))


def test_oversized_arrays_and_bad_offsets_or_strides_are_refused_and_counted(tmp_path: Path,
                                                                            fresh_domain_id: int) -> None:
    """Stands for ``ros2 topic pub`` of a 10^4-element array, and of commands with ``data_offset: 7`` or
    ``stride: 999``, to a running plant (issue 11: the others were accepted): each is refused and counted on
    ``/plant/input_faults``, and none is applied. The 80 kB array and a 0.9 MB command of 25000 layout dimensions
    (55 ms to deserialize) are refused unread, by their byte length (``commands:oversized``). A 10^6-element
    array, 8 MB, never reaches the plant's best-effort reader whole (the transport drops it before rclpy sees
    it): the next message read shows the gap in the publisher's sequence numbers, and the plant counts it
    (``commands_superseded``: each of the three sent)."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from smc_control.runtime.monitor import _Monitor
    from smc_msgs_py import qos
    from smc_msgs_py.conversions import make_command_msg, read_record, set_float_data

    plant = start_node("plant", "smc_plant_sim.nodes.plant_node", run_dir=tmp_path, domain_id=fresh_domain_id)
    mon = _Monitor(fresh_domain_id)
    try:
        states = _collect(mon, JointState, topics.JOINT_STATES, qos.LOOP_READ)
        faults = _collect(mon, Float64MultiArray, "/plant/input_faults", qos.RECORD)
        diags = _collect(mon, Float64MultiArray, topics.PLANT_DIAGNOSTICS, qos.RECORD)
        pub = mon.node.create_publisher(Float64MultiArray, topics.CONTROLLER_COMMANDS, qos.PUBLISH)
        _wait_for_plant(mon, pub, states, faults)
        mon.spin(0.3)
        huge = Float64MultiArray()
        set_float_data(huge, [6.0] * 10**4)
        dims = make_command_msg("voltage", 1)
        set_float_data(dims, [6.0])
        dims.layout.dim += [MultiArrayDimension(label="x" * 20, size=1, stride=1) for _ in range(25000)]
        too_big = Float64MultiArray()
        set_float_data(too_big, [6.0] * 10**6)
        shifted = make_command_msg("voltage", 1)
        set_float_data(shifted, [6.0])
        shifted.layout.data_offset = 7
        strided = make_command_msg("voltage", 1)
        set_float_data(strided, [6.0])
        strided.layout.dim[0].stride = 999
        seen: list[tuple[float, float]] = []  # (commands_superseded, commands:oversized) after each phase
        for phase in ((huge, dims), (too_big, shifted, strided)):
            for msg in phase:
                for _ in range(3):
                    pub.publish(msg)
                    mon.spin(0.2)
            mon.spin(1.2)  # the counts come with the periodic records
            seen.append((read_record(diags[-1])["commands_superseded"][0],
                         read_record(faults[-1])["commands:oversized"][0]))
        counts = read_record(faults[-1])
        assert seen[0][1] >= 2, counts  # 80 kB and 0.9 MB: arrived and refused unread
        # 8 MB: each one sent either arrived whole and was refused, or never did and is in the gap the offset message
        # read after it shows in the publisher's sequence numbers
        assert (seen[1][0] - seen[0][0]) + (seen[1][1] - seen[0][1]) >= 3, seen
        assert counts["commands:layout"][0] >= 2, counts  # the offset and the stride
        rec = read_record(diags[-1])
        assert rec["commands_accepted"][0] == 0 and rec["watchdog_active"][0] == 1.0
        assert all(s.position[0] == 0.0 for s in states)  # 6 V never applied: the valve stays closed
    finally:
        mon.close()
        stop_processes([plant])


def test_two_smc_runs_started_at_once_in_one_namespace_never_mix(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for two ``ros2 launch`` of the bench typed at the same moment into one namespace (issue 10: the
    second one's bag recorded the first one's data): the one started later sees the earlier one's monitor and
    refuses (exit 2); if discovery is too slow for that, both see their node names doubled before the origin
    and refuse. Never two runs exit 0, and a run that exits 0 has a bag of one experiment."""
    runs = [subprocess.Popen([*SMC, "run", "--duration", "2", "--bag", str(tmp_path / f"bag{k}"), "--start-delay",
                              "0.3", "--domain-id", str(fresh_domain_id), "--namespace", "same"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for k in range(2)]
    outs = [p.communicate(timeout=240) for p in runs]
    codes = [p.returncode for p in runs]
    print(f"exit codes of the two runs: {codes}")
    assert sorted(codes) in ([0, 2], [2, 2]), (codes, outs)
    for k, (code, (_out, err)) in enumerate(zip(codes, outs, strict=True)):
        if code == 2:
            assert "another experiment is running in namespace /same" in err, err
        else:
            load_run(tmp_path / f"bag{k}", t_max_s=2.0)  # refuses two origins or two controllers
