"""The bags' format as Jazzy's rosbag2 writes it (smc_control.bag_mcap): zstd-compressed chunks (or none),
``ROS_DISTRO`` and ``ros_distro: jazzy``, each channel's ``topic_type_hash``, and a bag split by size or duration
into several files that metadata.yaml lists and every reader of the project (bags.py, ``smc bag repair``,
``smc analyze``) takes as one bag; bags of one uncompressed file (what the recorder wrote before) still read.

Each file is also opened with the ``mcap`` package's own reader, as a user's tool opens it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer
from ruamel.yaml import YAML
from test_bags import float_array, joint_state

from smc_control.bag_writer import RawBagWriter, make_qos
from smc_control.bags import (
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    BagBudgetError,
    BagError,
    check_bag,
    jazzy_typestore,
    read_topics,
)
from smc_control.commands.bag import repair_bag

TS = jazzy_typestore()
T0_NS = 1_765_000_000_000_000_000
QOS = make_qos(reliability=2, durability=2, depth=1)


def storage_files(bag: Path) -> list[Path]:
    """The bag's ``.mcap`` files in their order (``x_2.mcap`` before ``x_10.mcap``)."""
    return sorted(bag.glob("*.mcap"), key=lambda p: (len(p.stem), p.stem))


def _metadata(bag: Path) -> dict[str, Any]:
    info: dict[str, Any] = YAML(typ="safe").load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return info


def _write(path: Path, n: int, *, flush_every: int = 0, **options: Any) -> None:
    """``n`` JointState samples and ``n`` 17-value records at 1 kHz, as the loop's topics."""
    with RawBagWriter(path, **options) as bag:
        js = bag.add_topic("/joint_states", JOINT_STATE, [QOS])
        rec = bag.add_topic("/controller/state", FLOAT64_MULTI_ARRAY)
        for i in range(n):
            t = T0_NS + i * 1_000_000
            bag.write(js, t + 100_000, joint_state(t, ["valve"], [i * 1e-3], [1.0], []))
            bag.write(rec, t + 200_000, float_array([float(i)] * 17, ["stamp_s"]))
            if flush_every and (i + 1) % flush_every == 0:
                bag.flush()


def _check_mcap_file(path: Path, compression: str) -> dict[str, int]:
    """What a user's MCAP tool sees in one file: profile, chunks' compression, ROS_DISTRO, the channels' QoS and
    type hash; returns the messages per topic."""
    with path.open("rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        assert {c.compression for c in summary.chunk_indexes} == {compression}
        distro = [m.metadata for m in reader.iter_metadata() if m.name == "rosbag2"]
        assert distro and distro[0]["ROS_DISTRO"] == "jazzy"
        for channel in summary.channels.values():
            msgtype = summary.schemas[channel.schema_id].name
            assert summary.schemas[channel.schema_id].encoding == "ros2msg"
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"] == TS.hash_rihs01(msgtype)
            assert "offered_qos_profiles" in channel.metadata
        assert summary.statistics is not None
        return {summary.channels[cid].topic: n for cid, n in summary.statistics.channel_message_counts.items()}


def test_a_bag_has_zstd_chunks_and_names_jazzy_as_rosbag2_writes_it(tmp_path: Path) -> None:
    n = 3000
    _write(tmp_path / "b", n)
    (storage,) = storage_files(tmp_path / "b")
    assert storage.name == "b_0.mcap"
    assert _check_mcap_file(storage, "zstd") == {"/joint_states": n, "/controller/state": n}
    info = _metadata(tmp_path / "b")
    assert info["ros_distro"] == "jazzy" and info["relative_file_paths"] == ["b_0.mcap"]
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"]["type_description_hash"]
              for t in info["topics_with_message_count"]}
    assert hashes == {"/joint_states": TS.hash_rihs01(JOINT_STATE),
                      "/controller/state": TS.hash_rihs01(FLOAT64_MULTI_ARRAY)}
    # the project's reader reads it back, value for value
    series: Any = read_topics(tmp_path / "b", ["/joint_states", "/controller/state"])
    np.testing.assert_array_equal(series["/joint_states"].position[:, 0], np.arange(n) * 1e-3)
    np.testing.assert_array_equal(series["/controller/state"].data[:, 0], np.arange(n, dtype=float))
    assert check_bag(tmp_path / "b", ["/joint_states"]).ok
    # the same messages without compression: chunks stored as they are, and several times the size
    _write(tmp_path / "u", n, compression="none")
    (plain,) = storage_files(tmp_path / "u")
    _check_mcap_file(plain, "")
    print(f"{n} samples and records: {storage.stat().st_size} bytes zstd, {plain.stat().st_size} uncompressed")
    assert storage.stat().st_size * 4 < plain.stat().st_size


def _check_split(bag: Path, n: int) -> list[dict[str, Any]]:
    info = _metadata(bag)
    files = storage_files(bag)
    assert [f.name for f in files] == [f"{bag.name}_{i}.mcap" for i in range(len(files))]
    assert info["relative_file_paths"] == [f.name for f in files] == [f["path"] for f in info["files"]]
    counts = [_check_mcap_file(f, "zstd") for f in files]
    assert [sum(c.values()) for c in counts] == [f["message_count"] for f in info["files"]]
    assert sum(c["/joint_states"] for c in counts) == n and info["message_count"] == 2 * n
    series: Any = read_topics(bag, ["/joint_states", "/controller/state"])
    np.testing.assert_array_equal(series["/joint_states"].position[:, 0], np.arange(n) * 1e-3)
    assert np.all(np.diff(series["/controller/state"].t_recv_ns) > 0)
    assert check_bag(bag, ["/joint_states", "/controller/state"]).ok
    assert repair_bag(bag).status == "whole"
    return list(info["files"])


def test_a_bag_splits_by_size_and_by_duration_and_reads_as_one(tmp_path: Path) -> None:
    n = 4000
    _write(tmp_path / "by_size", n, flush_every=250, max_file_bytes=20_000)
    files = _check_split(tmp_path / "by_size", n)
    assert len(files) >= 3
    _write(tmp_path / "by_time", n, max_file_duration_s=1.0)
    files = _check_split(tmp_path / "by_time", n)
    assert len(files) == 4  # 4 s of samples, a file a second
    assert all(f["duration"]["nanoseconds"] < 1_000_000_000 for f in files)
    # the budget is the whole bag's, every file together
    per = len(joint_state(T0_NS, ["valve"], [0.0], [1.0], [])) + 47
    bag = RawBagWriter(tmp_path / "budget", max_bytes=50 * per, max_file_duration_s=0.01).open()
    conn = bag.add_topic("/joint_states", JOINT_STATE)
    written = 0
    for i in range(100):
        try:
            bag.write(conn, T0_NS + i * 1_000_000, joint_state(T0_NS, ["valve"], [0.0], [1.0], []))
            written += 1
        except BagBudgetError:
            break
    bag.close()
    assert written == 50 and len(storage_files(tmp_path / "budget")) == 5
    # a sqlite3 bag is one file; an unknown compression is refused
    with pytest.raises(BagError, match="needs the mcap storage"):
        RawBagWriter(tmp_path / "sq", storage="sqlite3", max_file_duration_s=1.0)
    with pytest.raises(BagError, match="compression 'lz5' unknown"):
        RawBagWriter(tmp_path / "lz", compression="lz5")


def test_a_killed_split_bag_is_repaired_and_a_bag_of_one_plain_file_still_reads(tmp_path: Path) -> None:
    # a recorder killed while writing its third file: no metadata.yaml, the last file without summary
    bag = RawBagWriter(tmp_path / "killed", max_file_duration_s=1.0).open()
    conn = bag.add_topic("/controller/state", FLOAT64_MULTI_ARRAY)
    for i in range(2500):
        bag.write(conn, T0_NS + i * 1_000_000, float_array([float(i)], []))
        if (i + 1) % 100 == 0:
            bag.flush()
    files = storage_files(tmp_path / "killed")
    assert len(files) == 3 and not (tmp_path / "killed" / "metadata.yaml").exists()
    report = repair_bag(tmp_path / "killed")
    print(report.summary())
    assert report.status == "repaired" and report.counts == {"/controller/state": 2500}
    info = _metadata(tmp_path / "killed")
    assert info["relative_file_paths"] == [f.name for f in files] and info["ros_distro"] == "jazzy"
    series: Any = read_topics(tmp_path / "killed", ["/controller/state"])
    np.testing.assert_array_equal(series["/controller/state"].data[:, 0], np.arange(2500, dtype=float))
    assert _check_mcap_file(files[-1], "zstd") == {"/controller/state": 500}  # rewritten, still compressed
    # a bag of the earlier form: one uncompressed file <name>.mcap, ros_distro rosbags (rosbags' own writer)
    old = tmp_path / "old"
    with Writer(old, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c = writer.add_connection("/controller/state", FLOAT64_MULTI_ARRAY, typestore=TS)
        for i in range(10):
            writer.write(c, T0_NS + i, float_array([float(i)], []))
    assert [f.name for f in storage_files(old)] == ["old.mcap"]
    assert check_bag(old, ["/controller/state"]).ok and repair_bag(old).status == "whole"
    got: Any = read_topics(old, ["/controller/state"])
    np.testing.assert_array_equal(got["/controller/state"].data[:, 0], np.arange(10, dtype=float))


def test_smc_run_records_a_compressed_split_bag_that_smc_analyze_reads(tmp_path: Path, fresh_domain_id: int) -> None:
    """``smc run`` of the EGR benchmark with every topic, the bag split every second by the recorder's
    ``max_bag_duration_s``: the run's own read-back passes (exit 0), every file is zstd-compressed and names
    jazzy, and ``smc analyze`` reads the split bag."""
    bag = tmp_path / "bag"
    done = subprocess.run([sys.executable, "-m", "smc_control.cli", "run", "--duration", "3", "--bag", str(bag),
                           "--start-delay", "0.3", "--domain-id", str(fresh_domain_id),
                           "--param", "recorder.max_bag_duration_s=1"],
                          capture_output=True, text=True, timeout=180, check=False)
    assert done.returncode == 0, done.stdout + done.stderr
    files = storage_files(bag)
    assert len(files) >= 3, files  # 3 s of experiment, after the start-up and 0.3 s of pre-roll
    for f in files:
        _check_mcap_file(f, "zstd")
    info = _metadata(bag)
    assert info["ros_distro"] == "jazzy" and info["relative_file_paths"] == [f.name for f in files]
    types = {t["topic_metadata"]["name"]: t["topic_metadata"]["type"] for t in info["topics_with_message_count"]}
    assert {t: types.get(t) for t in ("/controller/state", "/plant/diagnostics", "/controller/commands")} == {
        "/controller/state": "smc_msgs/msg/ControllerState", "/plant/diagnostics": "smc_msgs/msg/PlantDiagnostics",
        "/controller/commands": "smc_msgs/msg/Command"}, types  # the records by name (test_record_types.py)
    t0 = time.monotonic()
    analyzed = subprocess.run([sys.executable, "-m", "smc_control.cli", "analyze", str(bag), "--json"],
                              capture_output=True, text=True, timeout=180, check=False)
    assert analyzed.returncode == 0, analyzed.stdout + analyzed.stderr
    metrics = json.loads(analyzed.stdout)
    print(f"smc analyze of {len(files)} files: {time.monotonic() - t0:.1f} s, keys {sorted(metrics)[:6]}")
    assert metrics["trajectory"] == "egr_benchmark", metrics
    assert metrics["latency_p50_ms"] > 0, metrics  # the commands paired with the records that answer them
