"""The recorder's rules without ROS (smc_control.recording), and its parameters declared from their specs."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from smc_control.recorder_schema import recorder_node_specs, recorder_parameter_specs
from smc_control.recording import (
    BEST_EFFORT,
    RELIABLE,
    TRANSIENT_LOCAL,
    VOLATILE,
    Oversized,
    adaptive_policies,
    fault_records,
    summary,
    wanted_topics,
    weaker,
)


def _profile(reliability: int, durability: int) -> Any:
    return SimpleNamespace(reliability=reliability, durability=durability)


def test_the_topics_parameter_names_the_topics_or_every_one() -> None:
    resolve = {"joint_states": "/ns/joint_states"}.get
    assert wanted_topics(["*"], lambda t: t) is None
    assert wanted_topics([], lambda t: t) is None
    assert wanted_topics(["joint_states", "*"], lambda t: resolve(t) or t) == {"/ns/joint_states",
                                                                               "/parameter_events"}


def test_the_subscription_matches_every_publisher_and_weakens_for_a_new_one() -> None:
    assert adaptive_policies([]) == (RELIABLE, VOLATILE)
    assert adaptive_policies([_profile(RELIABLE, TRANSIENT_LOCAL)]) == (RELIABLE, TRANSIENT_LOCAL)
    both = [_profile(RELIABLE, TRANSIENT_LOCAL), _profile(BEST_EFFORT, VOLATILE)]
    assert adaptive_policies(both) == (BEST_EFFORT, VOLATILE)
    assert adaptive_policies([_profile(RELIABLE, TRANSIENT_LOCAL), _profile(RELIABLE, VOLATILE)]) == (RELIABLE,
                                                                                                      VOLATILE)
    have = _profile(RELIABLE, TRANSIENT_LOCAL)
    assert weaker(_profile(BEST_EFFORT, TRANSIENT_LOCAL), have) and weaker(_profile(RELIABLE, VOLATILE), have)
    assert not weaker(have, have) and not weaker(have, _profile(BEST_EFFORT, VOLATILE))


def test_oversized_messages_are_counted_by_topic_warned_once_and_reported_at_the_close() -> None:
    warned: list[str] = []
    oversized = Oversized(1024, warned.append)
    for size in (2000, 5000, 3000):
        oversized.refuse("/big", size)
    assert oversized.by_topic == {"/big": [3, 5000]} and len(warned) == 1 and "2000 bytes" in warned[0]
    bag: Any = SimpleNamespace(full=None, path=Path("b"), max_bytes=10, bytes_written=5, n_written=1, full_at_ns=0)
    records = fault_records(bag, oversized)
    assert records == [{"fault": "message_oversized", "topic": "/big", "refused": 3, "largest_bytes": 5000,
                        "max_message_bytes": 1024}]
    bag.full = "bag b reached its budget"
    assert [r["fault"] for r in fault_records(bag, oversized)] == ["bag_budget_reached", "message_oversized"]
    text = summary(bag, {"/a": 4}, 2.0, {"/a", "/never", "/skipped"}, {"/skipped"}, oversized)
    assert text.splitlines() == [
        "bag b closed: 4 messages on 1 topics in 2.0 s", "  /a: 4", "  /never: never published",
        "  /big: 3 oversized messages refused (largest 5000 bytes > max_message_bytes = 1024)",
        "  recording stopped: bag b reached its budget"]


def test_the_run_settable_specs_are_the_nodes_own() -> None:
    node = recorder_node_specs()
    assert all(spec.read_only for spec in node.values())
    run = ("max_bag_bytes", "max_message_bytes", "chunk_compression", "max_bag_size_bytes", "max_bag_duration_s",
           "record_types")
    assert recorder_parameter_specs() == {k: node[k] for k in run}


def test_a_recorder_parameter_out_of_range_exits_2_with_one_line(tmp_path: Path, fresh_domain_id: int) -> None:
    """Stands for ``ros2 run smc_control recorder --ros-args -p queue_depth:=0``: refused before anything is
    recorded, one line naming the parameter and its range (it was rclpy's traceback, exit 1)."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(fresh_domain_id),
               ROS_LOG_DIR=str(tmp_path / "log"))
    bag = tmp_path / "bag"
    done = subprocess.run([sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args", "-p",
                           f"bag_path:={bag}", "-p", "queue_depth:=0"], env=env, capture_output=True, text=True,
                          timeout=120, check=False)
    err = done.stderr.strip()
    assert done.returncode == 2, done.stdout + err
    assert len(err.splitlines()) == 1 and "queue_depth" in err and "[1, 100000]" in err and "Traceback" not in err
    assert not bag.exists()
