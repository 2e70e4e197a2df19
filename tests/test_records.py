"""The records' bounds: the bag's budget through a real ``smc run``, an oversized message refused by a real
recorder process, and a long bag read back without holding it in memory.

Nothing here is timed: the budget test asserts the exit, the one line, the bag whole and the stop recorded; the
oversized test the counts; the memory test the peak resident size of a reading process (RUSAGE_CHILDREN) against
the same reader on a short bag of the same topics.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from smc_control import bags as bags_mod
from smc_control.bag_writer import RawBagWriter
from smc_control.bags import check_bag, jazzy_typestore
from smc_msgs_py.layouts import PREVIEW_DIM_LABELS, PREVIEW_HEADER_SIZE

SMC = [sys.executable, "-m", "smc_control.cli"]


def _env(tmp_path: Path, domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(domain),
               ROS_LOG_DIR=str(tmp_path / "ros_log"), PYTHONUNBUFFERED="1")
    return env


def test_smc_run_stops_at_the_bag_budget(tmp_path: Path, fresh_domain_id: int) -> None:
    budget = 400_000  # about a third of a second of the default run's 1.3 MB/s
    bag = tmp_path / "bag"
    done = subprocess.run([*SMC, "run", "--duration", "3", "--bag", str(bag), "--domain-id", str(fresh_domain_id),
                           "--param", f"recorder.max_bag_bytes={budget}"],
                          env=_env(tmp_path, fresh_domain_id), capture_output=True, text=True, timeout=240)
    out = done.stdout + done.stderr
    assert done.returncode == 1, out
    named = [line for line in out.splitlines() if "max_bag_bytes" in line]
    assert len(named) == 1, out
    assert f"budget of {budget} bytes" in named[0] and "--param recorder.max_bag_bytes=BYTES" in named[0]
    assert "Traceback" not in out
    # the bag is whole: metadata and storage agree, nothing for `smc bag repair` to do
    report = check_bag(bag)
    assert report.ok, report.summary()
    repair = subprocess.run([*SMC, "bag", "repair", str(bag)], capture_output=True, text=True, timeout=120)
    assert repair.returncode == 0 and "nothing to do" in repair.stdout, repair.stdout + repair.stderr
    # the stop is in the bag, and in the run's summary
    stops = [r for r in bags_mod.read_recorder_faults(bag) if r["fault"] == "bag_budget_reached"]
    assert len(stops) == 1 and stops[0]["max_bag_bytes"] == budget
    assert budget - 10_000 < stops[0]["bag_bytes"] <= budget   # short of it by less than one preview
    files = sum(f.stat().st_size for f in bag.iterdir())
    assert files < budget + 64 * 1024, files  # the budget, the summary and metadata.yaml
    summary = json.loads((tmp_path / "bag_run" / "metrics.json").read_text())
    assert [r["fault"] for r in summary["recorder_faults"]] == ["bag_budget_reached"]


def test_smc_run_refuses_a_budget_out_of_range(tmp_path: Path, fresh_domain_id: int) -> None:
    done = subprocess.run([*SMC, "run", "--duration", "1", "--bag", str(tmp_path / "bag"),
                           "--domain-id", str(fresh_domain_id), "--param", "recorder.max_bag_bytes=10"],
                          env=_env(tmp_path, fresh_domain_id), capture_output=True, text=True, timeout=120)
    assert done.returncode == 2, done.stdout + done.stderr
    assert "recorder.max_bag_bytes" in done.stderr and len(done.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "bag").exists()


FLOOD = r'''
import json, sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy
from sensor_msgs.msg import JointState

n_huge, n_normal, width = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = rclpy.create_node("foreign_publisher")
qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE)
pub = node.create_publisher(JointState, "/joint_states", qos)
executor = EventsExecutor()
executor.add_node(node)
t_give_up = time.monotonic() + 30.0
while time.monotonic() < t_give_up and pub.get_subscription_count() == 0:
    executor.spin_once(timeout_sec=0.05)
time.sleep(0.5)
huge = JointState(name=[f"j{i}" for i in range(width)], position=[0.5] * width, velocity=[0.0] * width,
                  effort=[0.0] * width)
small = JointState(name=["valve"], position=[0.1], velocity=[0.0])
for k in range(max(n_huge, n_normal)):
    if k < n_normal:
        pub.publish(small)
    if k < n_huge:
        pub.publish(huge)
    executor.spin_once(timeout_sec=0.002)
t_end = time.monotonic() + 3.0  # reliable: let every message arrive
while time.monotonic() < t_end:
    executor.spin_once(timeout_sec=0.05)
print(json.dumps({"huge": n_huge, "normal": n_normal}), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def test_recorder_refuses_and_counts_oversized_messages(tmp_path: Path, fresh_domain_id: int) -> None:
    env = _env(tmp_path, fresh_domain_id)
    bag = tmp_path / "bag"
    rec = subprocess.Popen([sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args",
                            "-p", f"bag_path:={bag}", "-p", "discovery_period_s:=0.1",
                            "-p", "topics:=['/joint_states']"],
                           env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    script = tmp_path / "flood.py"
    script.write_text(FLOOD)
    try:
        # 10^5 joints: a message of about 3.4 MB, 13 times the default max_message_bytes
        pub = subprocess.run([sys.executable, str(script), "8", "50", "100000"], env=env, capture_output=True,
                             text=True, timeout=120)
        assert pub.returncode == 0, pub.stderr
    finally:
        rec.send_signal(signal.SIGINT)
        try:
            log, _ = rec.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            rec.kill()
            log, _ = rec.communicate()
    assert rec.returncode == 0, log
    report = check_bag(bag)
    assert report.ok, report.summary()
    assert report.topics["/joint_states"].count == 50   # the normal messages, every one
    refused = [r for r in bags_mod.read_recorder_faults(bag) if r["fault"] == "message_oversized"]
    assert len(refused) == 1, refused
    assert refused[0]["topic"] == "/joint_states" and refused[0]["refused"] == 8
    assert refused[0]["largest_bytes"] > 3_000_000
    assert sum(f.stat().st_size for f in bag.iterdir()) < 200_000  # 8 x 3.4 MB were not written
    assert "8 oversized messages refused" in log


# -- read-back memory --------------------------------------------------------------------------------------

READER = r'''
import sys
from pathlib import Path
from smc_control.bags import read_topics
from smc_control.analysis.experiment_choice import read_previews
bag = Path(sys.argv[1])
series = read_topics(bag, ["/joint_states", "/controller/state"])
previews = read_previews(bag, "/reference")
print(len(series["/joint_states"]), len(series["/controller/state"]), len(previews))
'''

MEASURE = r'''
import resource, subprocess, sys
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
assert done.returncode == 0, done.stderr
print(done.stdout.strip(), resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss)
'''


def _write_long_bag(path: Path, n_samples: int, n_previews: int) -> None:
    """What the loop's readers read of a run, as the recorder writes it: 1 kHz JointState samples, 17-field
    controller records, previews of 1000 values."""
    ts = jazzy_typestore()
    js_t, arr_t = ts.types["sensor_msgs/msg/JointState"], ts.types["std_msgs/msg/Float64MultiArray"]
    layout_t, dim_t = ts.types["std_msgs/msg/MultiArrayLayout"], ts.types["std_msgs/msg/MultiArrayDimension"]
    header_t, time_t = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    t0 = 1_700_000_000 * 10**9
    record_dims = [dim_t(label=f"field{k}", size=1, stride=1) for k in range(17)]
    record_dims[0] = dim_t(label="stamp_s", size=1, stride=1)
    with RawBagWriter(path) as bag:
        js_c = bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        st_c = bag.add_topic("/controller/state", "std_msgs/msg/Float64MultiArray")
        ref_c = bag.add_topic("/reference", "std_msgs/msg/Float64MultiArray")
        every = max(1, n_samples // max(n_previews, 1))
        for i in range(n_samples):
            t = t0 + i * 1_000_000
            stamp = time_t(sec=t // 10**9, nanosec=t % 10**9)
            js = js_t(header=header_t(stamp=stamp, frame_id=""), name=["valve"], position=np.array([i * 1e-3]),
                      velocity=np.array([1.0]), effort=np.zeros(0))
            bag.write(js_c, t + 100_000, ts.serialize_cdr(js, "sensor_msgs/msg/JointState"))
            rec = arr_t(layout=layout_t(dim=record_dims, data_offset=0), data=np.full(17, float(i)))
            bag.write(st_c, t + 200_000, ts.serialize_cdr(rec, "std_msgs/msg/Float64MultiArray"))
            if i % every == 0:
                dims = [dim_t(label=PREVIEW_DIM_LABELS[0], size=500, stride=1000),
                        dim_t(label=PREVIEW_DIM_LABELS[1], size=1, stride=2),
                        dim_t(label=PREVIEW_DIM_LABELS[2], size=2, stride=2)]
                data = np.concatenate([[float(t0 // 10**9), 0.0, i * 1e-3, 1e-3], np.linspace(0.0, 1.0, 1000)])
                prev = arr_t(layout=layout_t(dim=dims, data_offset=PREVIEW_HEADER_SIZE), data=data)
                bag.write(ref_c, t + 300_000, ts.serialize_cdr(prev, "std_msgs/msg/Float64MultiArray"))


def _peak_rss_kb(tmp_path: Path, bag: Path) -> tuple[list[int], int]:
    """(what the reader read, its peak resident size in kB), measured by a process of its own."""
    (tmp_path / "reader.py").write_text(READER)
    done = subprocess.run([sys.executable, "-c", MEASURE, sys.executable, str(tmp_path / "reader.py"), str(bag)],
                          capture_output=True, text=True, timeout=600, check=True)
    *counts, peak = (int(x) for x in done.stdout.split())
    return counts, peak


def test_long_bag_is_read_back_without_holding_it(tmp_path: Path) -> None:
    n, n_prev = 120_000, 4_000   # 2 minutes of the loop's samples, a preview every 30 ms
    _write_long_bag(tmp_path / "long", n, n_prev)
    _write_long_bag(tmp_path / "short", 300, 10)
    counts, long_kb = _peak_rss_kb(tmp_path, tmp_path / "long")
    assert counts == [n, n, n_prev]
    _, short_kb = _peak_rss_kb(tmp_path, tmp_path / "short")
    # what the returned arrays take: 5 float64/int64 columns of the samples, 18 of the records; no previews' values
    arrays_mb = n * (5 + 18) * 8 / 1e6
    grown_mb = (long_kb - short_kb) / 1e3
    print(f"peak RSS: short bag {short_kb} kB, long bag {long_kb} kB: +{grown_mb:.1f} MB for {arrays_mb:.1f} MB "
          f"of arrays; the bag holds {(tmp_path / 'long' / 'long_0.mcap').stat().st_size / 1e6:.1f} MB")
    assert grown_mb < arrays_mb + 25.0


def test_write_counts_the_budget_in_payload_plus_record(tmp_path: Path) -> None:
    ts = jazzy_typestore()
    payload = ts.serialize_cdr(ts.types["std_msgs/msg/String"](data="x" * 100), "std_msgs/msg/String")
    warned: list[tuple[int, int]] = []
    per = len(payload) + bags_mod.MESSAGE_RECORD_BYTES
    bag = RawBagWriter(tmp_path / "b", max_bytes=10 * per, on_near_budget=lambda a, b: warned.append((a, b))).open()
    conn = bag.add_topic("/t", "std_msgs/msg/String")
    for _ in range(10):
        bag.write(conn, time.time_ns(), payload)
    assert warned == [(9 * per, 10 * per)]
    with pytest.raises(bags_mod.BagBudgetError):
        bag.write(conn, time.time_ns(), payload)
    with pytest.raises(bags_mod.BagBudgetError):
        bag.write(conn, time.time_ns(), b"")   # every later write, even one that would fit
    bag.write_records("/recorder/faults", ['{"fault": "bag_budget_reached"}'])
    assert bag.close() == {"/t": 10, "/recorder/faults": 1}
    assert check_bag(tmp_path / "b").ok
