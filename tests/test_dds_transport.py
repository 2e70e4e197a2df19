"""``SMC_DDS_TRANSPORT`` (smc_msgs_py.environment): the loopback-UDP default, on its own and on real processes.

Why it exists (docs/safety.md, "The DDS transport"): over Fast DDS's shared memory, a
killed reader can stall its writers' ``publish()`` for 0.3 to 1 s. The stall needs the kill to land while the
reader holds its port's lock, so it cannot be produced on demand; ``bench/shm_stall.py`` counts it over many kills.
What is tested here is the mechanism that avoids it: a process with ``udp`` (the default) maps no Fast DDS shared
memory, binds its sockets to 127.0.0.1 only, and still talks with a process of a plain ROS environment (shared
memory and UDP); a node started as ``ros2 run`` starts it, from a plain ROS shell, does the same; a fault experiment
picks it for every process, and says so in its description.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pytest

from smc_control.fault_plan import parse_fault
from smc_control.runtime.experiment import Experiment
from smc_control.runtime.processes import NodeProcess, start_node, stop_processes
from smc_control.runtime.spec import NODE_MODULES, ExperimentSpec
from smc_msgs_py import environment as envmod
from smc_msgs_py import topics

PROFILE_NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def _env(**values: str) -> dict[str, str]:
    return {"PATH": "/usr/bin", **values}


def test_udp_sets_the_loopback_profile_and_leaves_the_range_to_it() -> None:
    env = envmod.apply_defaults(_env(SMC_DDS_TRANSPORT="udp"))
    # udp is the default: unset gives the same environment
    unset = envmod.apply_defaults(_env())
    assert {k: v for k, v in unset.items() if k != "SMC_DDS_TRANSPORT"} == {
        k: v for k, v in env.items() if k != "SMC_DDS_TRANSPORT"}
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    profile = Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"])
    assert profile.read_text() == envmod.LOOPBACK_UDP_PROFILE
    root = ET.parse(profile).getroot()
    addresses = [a.text for a in root.iter(f"{PROFILE_NS}address")]
    # whitelist, metatraffic locator and initial peer: every address the profile names is the loopback
    assert addresses == ["127.0.0.1"] * 3
    assert [t.text for t in root.iter(f"{PROFILE_NS}useBuiltinTransports")] == ["false"]
    assert [t.text for t in root.iter(f"{PROFILE_NS}type")] == ["UDPv4"]
    # applying the defaults again changes nothing
    assert envmod.apply_defaults(dict(env)) == env


def test_shm_keeps_localhost_and_no_profile() -> None:
    env = envmod.apply_defaults(_env(SMC_DDS_TRANSPORT="shm"))
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in env


def test_an_explicit_choice_of_the_user_stands(capsys: pytest.CaptureFixture[str]) -> None:
    mine = _env(SMC_DDS_TRANSPORT="udp", FASTRTPS_DEFAULT_PROFILES_FILE="/etc/my_profile.xml")
    assert envmod.apply_defaults(dict(mine))["FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/my_profile.xml"
    subnet = envmod.apply_defaults(_env(SMC_DDS_TRANSPORT="udp", ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET"))
    assert subnet["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET" and "FASTRTPS_DEFAULT_PROFILES_FILE" not in subnet
    cyclone = envmod.apply_defaults(_env(SMC_DDS_TRANSPORT="udp", RMW_IMPLEMENTATION="rmw_cyclonedds_cpp"))
    assert cyclone["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST" and "FASTRTPS_DEFAULT_PROFILES_FILE" not in cyclone
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 2 and all(line.startswith("SMC_DDS_TRANSPORT=udp ignored: ") for line in lines), lines
    # left unset, the default steps aside silently for the user's own profile or range
    assert envmod.apply_defaults(_env(FASTRTPS_DEFAULT_PROFILES_FILE="/etc/my_profile.xml"))[
        "FASTRTPS_DEFAULT_PROFILES_FILE"] == "/etc/my_profile.xml"
    for rng in ("SUBNET", "SYSTEM_DEFAULT"):
        own = envmod.apply_defaults(_env(ROS_AUTOMATIC_DISCOVERY_RANGE=rng))
        assert own["ROS_AUTOMATIC_DISCOVERY_RANGE"] == rng and "FASTRTPS_DEFAULT_PROFILES_FILE" not in own
    assert capsys.readouterr().err == ""


def test_an_unknown_transport_is_one_line_and_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        envmod.apply_defaults(_env(SMC_DDS_TRANSPORT="default"))
    assert exc.value.code == 2
    assert capsys.readouterr().err == "SMC_DDS_TRANSPORT=default: not a transport; choose one of udp, shm\n"


def test_transport_applied_restores_the_environment() -> None:
    before = dict(os.environ)
    with envmod.transport_applied("udp"):
        assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
        assert os.environ["SMC_DDS_TRANSPORT"] == "udp"
    assert dict(os.environ) == before


def test_a_fault_experiment_picks_udp_and_a_plain_one_inherits(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("SMC_DDS_TRANSPORT", "shm")
    faulty = Experiment(ExperimentSpec(bag=tmp_path / "a", faults=(parse_fault("controller:kill@1"),)))
    plain = Experiment(ExperimentSpec(bag=tmp_path / "b"))
    assert faulty.transport == "udp" and faulty.description()["dds_transport"] == "udp"
    assert plain.transport is None and plain.description()["dds_transport"] == "shm"
    monkeypatch.delenv("SMC_DDS_TRANSPORT")
    assert Experiment(ExperimentSpec(bag=tmp_path / "b")).description()["dds_transport"] == "udp"
    assert Experiment(ExperimentSpec(bag=tmp_path / "c", dds_transport="shm",
                                     faults=(parse_fault("controller:kill@1"),))).transport == "shm"


# ----------------------------------------------------------------------------------------------------------
# Real processes


def _udp_local_addresses(pid: int) -> list[str]:
    """The local addresses (``a.b.c.d``) of the process's UDP/IPv4 sockets."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    with open(f"/proc/{pid}/net/udp") as table:
        next(table)
        for row in table:
            cols = row.split()
            if cols[9] in inodes:
                hex_ip = cols[1].split(":")[0]
                out.append(".".join(str(int(hex_ip[i:i + 2], 16)) for i in (6, 4, 2, 0)))
    return out


def _shm_maps(pid: int) -> set[str]:
    with open(f"/proc/{pid}/maps") as maps:
        return {line.split()[-1] for line in maps if "/dev/shm/fastrtps_" in line}


@pytest.fixture
def listener(fresh_domain_id: int) -> Iterator[tuple[object, list[int]]]:
    """A node of the test process, in a plain ROS environment (LOCALHOST, shared memory: what a ROS tool in a shell
    has), counting joint_states."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from smc_msgs_py import qos

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=fresh_domain_id)
    node = Node("transport_probe", context=ctx, start_parameter_services=False)
    heard = [0]
    node.create_subscription(JointState, topics.JOINT_STATES, lambda _m: heard.__setitem__(0, heard[0] + 1),
                             qos.RECORD)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        yield executor, heard
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.mark.parametrize("transport", ["udp", "shm"])
def test_a_udp_plant_uses_no_shared_memory_binds_loopback_only_and_is_heard(
        transport: str, tmp_path: Path, fresh_domain_id: int, listener: tuple[object, list[int]]) -> None:
    executor, heard = listener
    proc: NodeProcess = start_node("plant", NODE_MODULES["plant"], run_dir=tmp_path, domain_id=fresh_domain_id,
                                   transport=transport)
    try:
        deadline = time.monotonic() + 60.0
        while heard[0] < 50 and time.monotonic() < deadline and proc.alive():
            executor.spin_once(timeout_sec=0.05)  # type: ignore[attr-defined]
        assert heard[0] >= 50, f"heard {heard[0]} joint_states from a {transport} plant; log: {proc.log_tail(20)}"
        shm, addresses = _shm_maps(proc.pid), _udp_local_addresses(proc.pid)
    finally:
        stop_processes([proc])
    print(f"{transport}: shared memory {sorted(shm)}; UDP sockets on {addresses}")
    assert addresses, "the plant has no UDP socket: the check below would pass on nothing"
    if transport == "udp":
        assert not shm
        assert set(addresses) == {"127.0.0.1"}
    else:  # the control: shm does map Fast DDS shared memory (the check can fail)
        assert shm


def test_a_node_started_as_ros2_run_does_from_a_plain_ros_shell_uses_udp(
        tmp_path: Path, fresh_domain_id: int, listener: tuple[object, list[int]]) -> None:
    """The plant's installed executable (where ``ros2 run smc_plant_sim plant`` finds it), started with a plain ROS
    shell's environment (LOCALHOST, no SMC_DDS_TRANSPORT, no profile): it applies the default itself."""
    executor, heard = listener
    exe = Path(sys.executable).parent.parent / "lib" / "smc_plant_sim" / "plant"
    env = {k: v for k, v in os.environ.items()
           if k not in ("SMC_DDS_TRANSPORT", "FASTRTPS_DEFAULT_PROFILES_FILE", "SMC_START_GATE")}
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(fresh_domain_id),
               ROS_LOG_DIR=str(tmp_path / "log"))
    proc = subprocess.Popen([str(exe)], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60.0
        while heard[0] < 50 and time.monotonic() < deadline and proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)  # type: ignore[attr-defined]
        assert heard[0] >= 50, f"heard {heard[0]} joint_states from the plant started as ros2 run does"
        shm, addresses = _shm_maps(proc.pid), _udp_local_addresses(proc.pid)
    finally:
        proc.terminate()
        proc.wait(30)
    print(f"ros2 run plant: shared memory {sorted(shm)}; UDP sockets on {addresses}")
    assert not shm
    assert addresses and set(addresses) == {"127.0.0.1"}
