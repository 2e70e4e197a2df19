"""Recorder stopped by SIGINT, SIGTERM and SIGKILL, and ``smc bag repair`` (smc_control.commands.bag).

Offline: a bag written with the project's writer, flushed every 500 messages, is cut at many byte offsets (as a
killed process leaves it); the repair must give a bag that ``rosbags`` reads, holding exactly a prefix of the
messages, at least every message flushed before the cut's position and none that was not written.

Processes: one publisher sends ``/joint_states`` (best effort) and ``/controller/diagnostics`` (reliable) at
1 kHz, every message carrying its sequence number and its publication time (Unix ns); three recorders with the
default ``flush_period_s`` (1 s) record it at once. After the publisher's start one recorder is killed with
SIGKILL, one stopped with SIGINT and one with SIGTERM. Expectations: the SIGINT/SIGTERM bags are whole and hold
every message published up to the signal (less than ``IN_FLIGHT_S`` before it), as an unbroken prefix; the
SIGKILL bag, once repaired, opens with ``AnyReader`` and holds an unbroken prefix ending less than the flush
period (plus ``LATE_S`` of scheduling slack on the loaded machine) before the kill.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from smc_control.bag_writer import RawBagWriter
from smc_control.bags import check_bag, jazzy_typestore, read_float_arrays, read_joint_states
from smc_control.commands.bag import RepairError, main, repair_bag, scan_mcap
from smc_control.runtime.processes import clean_dead_dds_segments

FLUSH_PERIOD_S = 1.0  # the recorder's default
IN_FLIGHT_S = 0.1
LATE_S = 0.75
TOPICS = ("/joint_states", "/controller/diagnostics")

# ----------------------------------------------------------------------------------------------------------
# Offline: cut a flushed bag anywhere


def _float_array_cdr(values: list[float]) -> bytes:
    store = jazzy_typestore()
    cls = store.types["std_msgs/msg/Float64MultiArray"]
    layout = store.types["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    return bytes(store.serialize_cdr(cls(layout=layout, data=np.array(values)), "std_msgs/msg/Float64MultiArray"))


@dataclass
class Written:
    bag: Path
    mcap: Path
    flushed: list[tuple[int, int]]  # (file size after the flush, messages written before it)
    total: int


def _write_flushed_bag(path: Path, n: int = 2000, every: int = 500) -> Written:
    bag = RawBagWriter(path).open()
    conn = bag.add_topic("/controller/diagnostics", "std_msgs/msg/Float64MultiArray")
    mcap = path / f"{path.name}_0.mcap"
    flushed = [(mcap.stat().st_size, 0)]
    for i in range(n):
        bag.write(conn, 1_700_000_000_000_000_000 + i * 1_000_000, _float_array_cdr([float(i)]))
        if (i + 1) % every == 0:
            assert bag.flush()
            flushed.append((mcap.stat().st_size, i + 1))
    # the writer is dropped without close(): as a killed process leaves it
    return Written(path, mcap, flushed, n)


def _values(bag: Path) -> list[float]:
    with AnyReader([bag], default_typestore=jazzy_typestore()) as reader:
        msgs: list[Any] = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()]
    return [float(m.data[0]) for m in msgs]


def test_repair_recovers_every_flushed_message_wherever_the_file_is_cut(tmp_path: Path) -> None:
    src = _write_flushed_bag(tmp_path / "src")
    assert not (src.bag / "metadata.yaml").exists()
    assert not check_bag(src.bag, []).ok
    end = src.flushed[-1][0]
    cuts = sorted({9, 50, *(s for s, _ in src.flushed), *(s - 1 for s, _ in src.flushed[1:]),
                   *(s + 700 for s, _ in src.flushed[:-1]), end // 3, end // 2, end - 17})
    for k, cut in enumerate(cuts):
        bag = tmp_path / f"cut{k}"
        shutil.copytree(src.bag, bag)
        with (bag / "src_0.mcap").open("r+b") as f:
            f.truncate(cut)
        report = repair_bag(bag)
        values = _values(bag)
        # the flushes bracket what can be recovered: all flushed before the cut, nothing not yet flushed
        lo = max(m for s, m in src.flushed if s <= cut)
        hi = min((m for s, m in src.flushed if s > cut), default=src.total)
        assert lo <= len(values) <= hi, (cut, len(values), lo, hi)
        assert values == [float(i) for i in range(len(values))], cut  # an unbroken prefix
        assert report.counts.get("/controller/diagnostics", 0) == len(values)
        assert check_bag(bag, []).ok or not values
        # a repaired bag is whole: repairing again does nothing
        assert repair_bag(bag).status == "whole"


def _whole_bag(path: Path, n: int = 1500) -> Path:
    """A closed bag (metadata.yaml written) of ``n`` messages in several chunks."""
    with RawBagWriter(path) as bag:
        conn = bag.add_topic("/controller/diagnostics", "std_msgs/msg/Float64MultiArray")
        for i in range(n):
            bag.write(conn, 1_700_000_000_000_000_000 + i * 1_000_000, _float_array_cdr([float(i)]))
            if (i + 1) % 500 == 0:
                bag.flush()
    return path


def test_a_truncated_bag_with_its_metadata_is_not_whole_and_is_repaired(tmp_path: Path) -> None:
    bag = _whole_bag(tmp_path / "cut")
    mcap = bag / "cut_0.mcap"
    with mcap.open("r+b") as f:
        f.truncate(mcap.stat().st_size * 2 // 3)
    assert not check_bag(bag, []).ok
    report = repair_bag(bag)
    print(report.summary())
    assert report.status == "repaired", report.summary()
    assert any("not whole" in p for p in report.problems)
    assert report.rewritten.startswith("rewritten whole")
    values = _values(bag)
    assert 500 <= len(values) < 1500 and values == [float(i) for i in range(len(values))]
    assert check_bag(bag, []).ok
    assert repair_bag(bag).status == "whole"


@pytest.mark.parametrize("garbage", ["{{{ not: yaml", "just a string\n", "rosbag2_bagfile_information: 3\n", ""])
def test_a_garbage_metadata_yaml_is_not_whole_and_is_rebuilt_from_the_storage(tmp_path: Path, garbage: str) -> None:
    bag = _whole_bag(tmp_path / "garbage")
    storage = (bag / "garbage_0.mcap").read_bytes()
    (bag / "metadata.yaml").write_text(garbage)
    report = repair_bag(bag)
    assert report.status == "repaired" and report.counts == {"/controller/diagnostics": 1500}, report.summary()
    assert (bag / "garbage_0.mcap").read_bytes() == storage  # a whole storage is not rewritten
    assert check_bag(bag, []).ok and len(_values(bag)) == 1500


def test_metadata_counts_that_disagree_with_the_storage_are_rebuilt(tmp_path: Path) -> None:
    bag = _whole_bag(tmp_path / "counts")
    meta = bag / "metadata.yaml"
    meta.write_text(meta.read_text().replace("message_count: 1500", "message_count: 1600"))
    assert not check_bag(bag, []).ok
    report = repair_bag(bag, dry_run=True)
    assert report.status == "would repair"
    assert any("metadata.yaml says 1600, storage holds 1500" in p for p in report.problems), report.problems
    assert repair_bag(bag).status == "repaired"
    assert check_bag(bag, []).ok


def test_repair_cuts_in_place_when_there_is_no_room_for_a_copy(tmp_path: Path,
                                                                monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    from smc_control.commands import bag as bag_repair

    src = _write_flushed_bag(tmp_path / "nospace")

    def no_room(*_: Any) -> Any:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(bag_repair, "_rewrite", no_room)
    report = repair_bag(src.bag)
    assert "in place" in report.rewritten, report.summary()
    assert len(_values(src.bag)) == src.total and check_bag(src.bag, []).ok


def test_repair_whole_dry_run_and_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    whole = tmp_path / "whole"
    with RawBagWriter(whole) as bag:
        conn = bag.add_topic("/controller/diagnostics", "std_msgs/msg/Float64MultiArray")
        bag.write(conn, 1, _float_array_cdr([1.0]))
    before = {p.name: p.read_bytes() for p in whole.iterdir()}
    assert repair_bag(whole).status == "whole"
    assert {p.name: p.read_bytes() for p in whole.iterdir()} == before

    killed = _write_flushed_bag(tmp_path / "killed")
    size = killed.mcap.stat().st_size
    report = repair_bag(killed.bag, dry_run=True)
    assert report.status == "would repair" and report.counts == {"/controller/diagnostics": killed.total}
    assert killed.mcap.stat().st_size == size and not (killed.bag / "metadata.yaml").exists()

    assert main(["repair", str(killed.bag)]) == 0
    assert "repaired: 2000 messages" in capsys.readouterr().out
    assert scan_mcap(killed.mcap).has_footer

    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(RepairError, match=r"no \.mcap file"):
        repair_bag(empty)
    (empty / "x.mcap").write_bytes(b"not an mcap file")
    with pytest.raises(RepairError, match="not an MCAP file"):
        repair_bag(empty)
    assert main(["repair", str(empty)]) == 1
    assert main(["frobnicate"]) == 2


# ----------------------------------------------------------------------------------------------------------
# Real processes

PUBLISHER = r'''
import json, sys, time
import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

duration_s, n_subs = float(sys.argv[1]), int(sys.argv[2])
rclpy.init()
node = rclpy.create_node("repair_test_publisher")
js_pub = node.create_publisher(JointState, "/joint_states", QoSProfile(depth=1,
                               reliability=ReliabilityPolicy.BEST_EFFORT))
dg_pub = node.create_publisher(Float64MultiArray, "/controller/diagnostics", QoSProfile(depth=1000,
                               reliability=ReliabilityPolicy.RELIABLE))
executor = EventsExecutor()
executor.add_node(node)
t_give_up = time.monotonic() + 30.0
while time.monotonic() < t_give_up and min(js_pub.get_subscription_count(), dg_pub.get_subscription_count()) < n_subs:
    executor.spin_once(timeout_sec=0.05)
time.sleep(0.5)
stamps = []
js = JointState(name=["valve"])
arr = Float64MultiArray()

def tick():
    t_ns = time.time_ns()
    seq = float(len(stamps))
    js.header.stamp.sec, js.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    js.position = [seq]
    js_pub.publish(js)
    arr.data = [seq]
    dg_pub.publish(arr)
    stamps.append(t_ns)

print("started", flush=True)
timer = node.create_timer(1e-3, tick)
t_end = time.monotonic() + duration_s
while time.monotonic() < t_end:
    executor.spin_once(timeout_sec=0.01)
node.destroy_timer(timer)
print(json.dumps(stamps), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


@dataclass
class SignalRun:
    bags: dict[str, Path]  # signal name -> bag
    t_signal_ns: dict[str, int]  # wall clock just before the signal was sent
    codes: dict[str, int]
    logs: dict[str, str]
    stamps_ns: np.ndarray  # publication time of message i (both topics)


def _recorder(bag: Path, log: Path) -> subprocess.Popen[bytes]:
    args = [sys.executable, "-m", "smc_control.nodes.recorder_node", "--ros-args", "-p", f"bag_path:={bag}",
            "-p", "discovery_period_s:=0.1", "-p", f"topics:={list(TOPICS)}"]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with log.open("wb") as out:
        return subprocess.Popen(args, env=env, stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def signal_run(tmp_path_factory: pytest.TempPathFactory, module_domain_id: int) -> Iterator[SignalRun]:
    tmp = tmp_path_factory.mktemp("signals")
    order = {"SIGKILL": (signal.SIGKILL, 1.6), "SIGINT": (signal.SIGINT, 2.4), "SIGTERM": (signal.SIGTERM, 3.0)}
    bags = {name: tmp / f"bag_{name.lower()}" for name in order}
    logs = {name: tmp / f"recorder_{name.lower()}.log" for name in order}
    recorders = {name: _recorder(bags[name], logs[name]) for name in order}
    script = tmp / "publisher.py"
    script.write_text(PUBLISHER)
    pub = subprocess.Popen([sys.executable, str(script), "4.0", str(len(order))], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    t_sig: dict[str, int] = {}
    try:
        assert pub.stdout is not None
        line = pub.stdout.readline()
        assert line.strip() == "started", line + (pub.stderr.read() if pub.stderr else "")
        t0 = time.monotonic()
        for name, (sig, at_s) in order.items():
            time.sleep(max(0.0, t0 + at_s - time.monotonic()))
            t_sig[name] = time.time_ns()
            recorders[name].send_signal(sig)
        out, err = pub.communicate(timeout=60)
        assert pub.returncode == 0, err
        stamps = np.array(json.loads(out.strip().splitlines()[-1]), dtype=np.int64)
        codes = {name: proc.wait(timeout=20) for name, proc in recorders.items()}
    finally:
        for rec in recorders.values():
            if rec.poll() is None:
                rec.kill()
                rec.wait()
        if pub.poll() is None:
            pub.kill()
            pub.wait()
        clean_dead_dds_segments()
    yield SignalRun(bags, t_sig, codes, {n: p.read_text(errors="replace") for n, p in logs.items()}, stamps)


def _seqs(bag: Path) -> dict[str, np.ndarray]:
    return {"/joint_states": read_joint_states(bag).position[:, 0],
            "/controller/diagnostics": read_float_arrays(bag, "/controller/diagnostics").data[:, 0]}


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM"])
def test_stop_signal_gives_a_whole_bag_with_every_message_up_to_the_signal(signal_run: SignalRun, name: str) -> None:
    bag = signal_run.bags[name]
    assert signal_run.codes[name] == 0, signal_run.logs[name]
    report = check_bag(bag, list(TOPICS))
    assert report.ok, report.summary()
    t_sig = signal_run.t_signal_ns[name]
    due = int(np.count_nonzero(signal_run.stamps_ns < t_sig - int(IN_FLIGHT_S * 1e9)))
    before = int(np.count_nonzero(signal_run.stamps_ns < t_sig))
    assert due > 500, f"publisher sent only {due} messages before the signal"
    for topic, seq in _seqs(bag).items():
        np.testing.assert_array_equal(seq, np.arange(len(seq)))  # nothing missing before the last one
        print(f"{name} {topic}: {before} published before the signal, {len(seq)} recorded "
              f"({len(seq) - before:+d}: delivered during the drain)")
        assert len(seq) >= due, (topic, len(seq), due)


def test_sigkill_bag_is_repaired_and_loses_less_than_the_flush_period(signal_run: SignalRun) -> None:
    bag = signal_run.bags["SIGKILL"]
    assert signal_run.codes["SIGKILL"] == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    assert not check_bag(bag, list(TOPICS)).ok
    report = repair_bag(bag)
    assert report.status == "repaired"
    print(report.summary())
    with AnyReader([bag], default_typestore=jazzy_typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        last_log_ns = max(t for _, t, _ in reader.messages())
    assert check_bag(bag, list(TOPICS)).ok
    t_kill = signal_run.t_signal_ns["SIGKILL"]
    before = int(np.count_nonzero(signal_run.stamps_ns < t_kill))
    for topic, seq in _seqs(bag).items():
        np.testing.assert_array_equal(seq, np.arange(len(seq)))
        assert counts[topic] == len(seq) > 0
        lost_s = (t_kill - int(signal_run.stamps_ns[len(seq) - 1])) / 1e9
        print(f"SIGKILL {topic}: {before} published before the kill, {len(seq)} recovered; "
              f"lost the last {lost_s:.3f} s")
        assert 0.0 <= lost_s < FLUSH_PERIOD_S + LATE_S, lost_s
    assert last_log_ns < t_kill
