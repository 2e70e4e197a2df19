"""The loop beside its neighbours: retuning as fast as answered and tools killed beside the bench trip nothing.

``smc run`` as a user types it (composed, the default environment: ``SMC_DDS_TRANSPORT`` unset), while a
neighbour process sets ``super_twisting.k1`` on the controller as fast as each request is answered, and another
tool joins, reads ``/joint_states`` for 0.6 s and is SIGKILLed, every second. Over Fast DDS shared memory a
reader killed while holding its port's lock stalls every process writing to it for 0.33 to 1 s
(docs/safety.md), which trips the plant's 50 ms watchdog: the project's processes therefore use loopback UDP
unless told ``shm``.

What must hold, read from the bag: no watchdog trip; every parameter set was answered and accepted and lands in
the bag as a parameter event; and the bench process maps no Fast DDS shared memory (the cause, checked
directly: with shared memory in use the stalls come by chance, the mapping always).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from smc_control import bags
from smc_control.runtime import results
from smc_control.runtime.processes import child_pids
from smc_control.runtime.spec import unavailable_reason

_UNAVAILABLE = unavailable_reason()
pytestmark = pytest.mark.skipif(bool(_UNAVAILABLE), reason=f"EGR scenario not available: {_UNAVAILABLE}")

SETTER = """
import sys, time, rclpy
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
rclpy.init()
node = rclpy.create_node("retuner")
client = node.create_client(SetParameters, "/controller/set_parameters")
assert client.wait_for_service(timeout_sec=60.0)
answered = accepted = 0
t_end = time.monotonic() + float(sys.argv[1])
while time.monotonic() < t_end:
    value = 250.0 if answered % 2 else 260.0
    fut = client.call_async(SetParameters.Request(
        parameters=[Parameter("super_twisting.k1", value=value).to_parameter_msg()]))
    rclpy.spin_until_future_complete(node, fut, timeout_sec=5.0)
    if fut.done():
        answered += 1
        accepted += all(r.successful for r in fut.result().results)
print(answered, accepted, flush=True)
"""

READER = """
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("echo_tool")
node.create_subscription(JointState, "/joint_states", lambda m: None, qos_profile_sensor_data)
rclpy.spin(node)
"""


def _shm_maps(pid: int) -> set[str]:
    with open(f"/proc/{pid}/maps") as maps:
        return {line.split()[-1] for line in maps if "/dev/shm/fastrtps_" in line}


def test_retuning_and_killed_tools_beside_a_default_bench_trip_nothing(tmp_path: Path, fresh_domain_id: int) -> None:
    env = {k: v for k, v in os.environ.items() if k != "SMC_DDS_TRANSPORT"}
    seconds = 6.0
    bag, log = tmp_path / "bag", tmp_path / "smc_run.log"
    with log.open("wb") as out:  # smc run as a user types it: composed, SCHED_FIFO where permitted
        bench = subprocess.Popen([sys.executable, "-m", "smc_control.cli", "run", "--duration", f"{seconds + 3:g}",
                                  "--bag", str(bag), "--start-delay", "0.5", "--domain-id", str(fresh_domain_id),
                                  "--param", "plant.command_timeout_s=0.05"],
                                 env=env, stdout=out, stderr=subprocess.STDOUT)
    killed, shm = 0, {"(not read)"}
    try:
        deadline = time.monotonic() + 120.0
        while "experiment running" not in log.read_text(errors="replace"):
            assert bench.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
            time.sleep(0.05)
        shm = set().union(*(_shm_maps(pid) for pid in child_pids(bench.pid)))
        setter = subprocess.Popen([sys.executable, "-c", SETTER, f"{seconds:g}"], env=env, stdout=subprocess.PIPE,
                                  text=True)
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            tool = subprocess.Popen([sys.executable, "-c", READER], env=env)
            time.sleep(0.6)
            tool.send_signal(signal.SIGKILL)
            tool.wait(10)
            killed += 1
            time.sleep(0.4)
        answer, _ = setter.communicate(timeout=60)
        code = bench.wait(120)
    finally:
        if bench.poll() is None:
            bench.kill()
            bench.wait(10)
    load_after = os.getloadavg()[0]
    answered, accepted = (int(x) for x in answer.split())
    timing = results.plant_timing(bag)
    sets = [msg for _t, msg in bags.read_messages(bag, "/parameter_events")
            if str(msg.node).lstrip("/") == "controller"
            and any(str(p.name) == "super_twisting.k1" for p in msg.changed_parameters)]
    print(f"{answered} sets answered ({accepted} accepted, {len(sets)} in the bag), {killed} tools SIGKILLed; "
          f"{timing.text()}; bench shared memory {sorted(shm)}; load after {load_after:.1f}")
    assert not shm, "the default bench maps Fast DDS shared memory"
    assert code == 0, log.read_text()[-2000:]
    assert answered > 50 and accepted == answered
    assert len(sets) == answered  # every change is in the record
    assert killed >= 5
    assert timing.watchdog_trips == 0, timing.text()
