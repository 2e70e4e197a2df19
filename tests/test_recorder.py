"""The recorder node against a real publisher process and real DDS: nothing lost, bytes exact, clean close.

The publisher (a script written by the test) sends 4 topics at 1 kHz (4 k msgs/s, two best effort, two reliable),
each message carrying its sequence number, and prints how many it sent. The recorder must hold exactly those
messages, in order, and close the bag (metadata.yaml, counts) on SIGINT and on SIGTERM. Set SMC_RECORDER_TEST_S
to run the publisher longer (the figure in docs/recording.md comes from 10 s).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from smc_control.bags import (
    check_bag,
    list_topics,
    offered_qos,
    read_float_arrays,
    read_joint_states,
    read_messages,
)
from smc_control.nodes.recorder_node import subscription_qos

PUBLISH_S = float(os.environ.get("SMC_RECORDER_TEST_S", "2.0"))
TOPICS = {  # topic -> reliable?
    "/joint_states": False,
    "/controller/commands": False,
    "/reference": True,
    "/controller/diagnostics": True,
}

PUBLISHER = r'''
import json, sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

duration_s = float(sys.argv[1])
topics = json.loads(sys.argv[2])
wait_for = json.loads(sys.argv[3])  # topics that must have a subscriber before publishing starts
rclpy.init()
node = rclpy.create_node("test_publisher")
pubs = {}
for name, reliable in topics.items():
    qos = QoSProfile(depth=1000 if reliable else 1,
                     reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)
    pubs[name] = node.create_publisher(JointState if name == "/joint_states" else Float64MultiArray, name, qos)
executor = EventsExecutor()
executor.add_node(node)
t_give_up = time.monotonic() + 20.0
while time.monotonic() < t_give_up and not (
    all(pubs[t].get_subscription_count() > 0 for t in wait_for) and node.count_subscribers("/parameter_events") > 0
):
    executor.spin_once(timeout_sec=0.05)
time.sleep(0.3)
node.declare_parameter("marker", 42)  # a parameter event the recorder must catch
sent = dict.fromkeys(topics, 0)
js = JointState(name=["valve"])
arr = Float64MultiArray()
arr.layout.dim = [MultiArrayDimension(label="volts", size=2, stride=2)]

def tick():
    for name, pub in pubs.items():
        seq = float(sent[name])
        if name == "/joint_states":
            js.header.stamp = node.get_clock().now().to_msg()
            js.position = [seq]
            js.velocity = [-seq]  # effort left empty on purpose
            pub.publish(js)
        else:
            arr.data = [seq, 0.5 * seq]
            pub.publish(arr)
        sent[name] += 1

timer = node.create_timer(1e-3, tick)
t_end = time.monotonic() + duration_s
while time.monotonic() < t_end:
    executor.spin_once(timeout_sec=0.01)
node.destroy_timer(timer)
t_end = time.monotonic() + 0.5  # let reliable retransmissions finish
while time.monotonic() < t_end:
    executor.spin_once(timeout_sec=0.05)
print(json.dumps(sent), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


@pytest.fixture
def ros_env(tmp_path: Path, fresh_domain_id: int) -> Iterator[dict[str, str]]:
    """Environment of every ROS process of a test: localhost discovery, a domain of the test's own (conftest's
    allocation: a domain of its own pid-derived choice met an earlier test's lingering publishers, whose QoS the
    recorder then wrote down), logs in tmp."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(fresh_domain_id)
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    env["PYTHONUNBUFFERED"] = "1"
    yield env


def start_recorder(env: dict[str, str], bag: Path, *params: str) -> subprocess.Popen[str]:
    args = [sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args", "-p", f"bag_path:={bag}",
            "-p", "discovery_period_s:=0.1"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(proc: subprocess.Popen[str], sig: int) -> tuple[int, str]:
    """Send ``sig``, wait; SIGKILL (and clean Fast DDS shared memory) only if it hangs."""
    proc.send_signal(sig)
    try:
        out, _ = proc.communicate(timeout=15)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        subprocess.run([str(Path(sys.executable).parent / "fastdds"), "shm", "clean"], check=False, capture_output=True)
        pytest.fail(f"process did not stop on signal {sig}:\n{out}")
    return proc.returncode, out


def publish(env: dict[str, str], tmp_path: Path, duration_s: float, wait_for: list[str]) -> dict[str, int]:
    script = tmp_path / "publisher.py"
    script.write_text(PUBLISHER)
    args = [sys.executable, str(script), str(duration_s), json.dumps(TOPICS), json.dumps(wait_for)]
    done = subprocess.run(args, check=False, env=env, capture_output=True, text=True, timeout=duration_s + 60)
    assert done.returncode == 0, done.stderr
    sent: dict[str, int] = json.loads(done.stdout.strip().splitlines()[-1])
    return sent


def test_recorder_keeps_every_message_at_4k_per_s(ros_env: dict[str, str], tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rec = start_recorder(ros_env, bag)
    try:
        sent = publish(ros_env, tmp_path, PUBLISH_S, list(TOPICS))
    finally:
        code, log = stop(rec, signal.SIGINT)
    assert code == 0, log
    # at 1 kHz for PUBLISH_S the timer fires about 1000 * PUBLISH_S times (timing is not asserted, only sanity)
    assert all(n > 100 * PUBLISH_S for n in sent.values()), sent
    report = check_bag(bag, [*TOPICS, "/parameter_events"])
    assert report.ok, report.summary()
    counts = {t: s.count for t, s in report.topics.items()}
    print(f"published {sent}; recorded {counts}")
    assert {t: counts[t] for t in TOPICS} == sent
    # every message once, in order, values as published
    js = read_joint_states(bag)
    np.testing.assert_array_equal(js.position[:, 0], np.arange(sent["/joint_states"]))
    np.testing.assert_array_equal(js.velocity[:, 0], -np.arange(sent["/joint_states"]))
    assert np.isnan(js.effort).all() and js.names == ("valve",)
    assert np.all(np.diff(js.t_stamp_ns) > 0) and np.all(np.diff(js.t_recv_ns) >= 0)
    # receive time follows the stamp by less than a second (same clock, same machine)
    assert np.all(js.t_recv_ns >= js.t_stamp_ns) and np.all(js.t_recv_ns - js.t_stamp_ns < 1_000_000_000)
    for topic in ("/controller/commands", "/reference", "/controller/diagnostics"):
        arr = read_float_arrays(bag, topic)
        assert arr.labels == ("volts",)
        np.testing.assert_array_equal(arr.data[:, 0], np.arange(sent[topic]))
        np.testing.assert_array_equal(arr.data[:, 1], 0.5 * np.arange(sent[topic]))
    events = [m for _, m in read_messages(bag, "/parameter_events") if m.node == "/test_publisher"]
    assert any(p.name == "marker" and p.value.integer_value == 42 for m in events for p in m.new_parameters)
    # offered QoS recorded as the publishers offered it
    qos = offered_qos(bag)
    for topic, reliable in TOPICS.items():
        assert [q.reliability.name for q in qos[topic]] == ["RELIABLE" if reliable else "BEST_EFFORT"]
    assert "closed:" in log and "/joint_states" in log


def test_recorder_topic_list_late_publisher_and_sigterm(ros_env: dict[str, str], tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rec = start_recorder(ros_env, bag, "topics:=['/joint_states', 'never_published']")
    try:
        while not bag.exists() and rec.poll() is None:  # the bag folder appears when the node is up
            time.sleep(0.05)
        time.sleep(0.5)  # the publisher starts after the recorder's first scans: only re-scans find it
        sent = publish(ros_env, tmp_path, 0.5, ["/joint_states"])
    finally:
        code, log = stop(rec, signal.SIGTERM)
    assert code == 0, log
    topics = list_topics(bag)
    assert set(topics) == {"/joint_states", "/parameter_events"}
    assert topics["/joint_states"].count == sent["/joint_states"]
    assert "/never_published: never published" in log
    assert (bag / "metadata.yaml").exists()


def test_recorder_refuses_an_existing_bag(ros_env: dict[str, str], tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    rec = start_recorder(ros_env, bag)
    out, _ = rec.communicate(timeout=30)
    assert rec.returncode == 2
    assert "exists already" in out
    assert list(bag.iterdir()) == []


def _qos(reliable: bool, latched: bool) -> QoSProfile:
    return QoSProfile(
        depth=1,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def test_subscription_qos_matches_every_publisher() -> None:
    # a reliable subscription does not match a best-effort publisher; a transient-local one no volatile publisher
    cases = [
        ([_qos(True, False)], (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)),
        ([_qos(False, False)], (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)),
        ([_qos(True, True)], (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)),
        ([_qos(True, True), _qos(False, False)], (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)),
        ([_qos(True, True), _qos(True, False)], (ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE)),
    ]
    for offered, (rel, dur) in cases:
        got = subscription_qos(offered, 1000)
        assert (got.reliability, got.durability, got.depth) == (rel, dur, 1000)
