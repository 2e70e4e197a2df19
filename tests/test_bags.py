"""bags.py: write bags with rosbags, read them back through bags.py, compare; broken bags give reports, not crashes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Reader, StoragePlugin, Writer

from smc_control.bag_writer import RawBagWriter, make_qos
from smc_control.bags import (
    FLOAT64_MULTI_ARRAY,
    JOINT_STATE,
    BagError,
    FloatArraySeries,
    JointStateSeries,
    check_bag,
    jazzy_typestore,
    list_topics,
    offered_qos,
    read_float_arrays,
    read_joint_states,
    read_messages,
    read_topic,
    read_topics,
)

TS = jazzy_typestore()
T0_NS = 1_765_000_000_123_456_789  # an absolute epoch time with all nanosecond digits used


def joint_state(t_ns: int, names: list[str], pos: list[float], vel: list[float], eff: list[float]) -> bytes:
    types = TS.types
    msg = types[JOINT_STATE](
        header=types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000),
            frame_id="",
        ),
        name=names,
        position=np.asarray(pos, np.float64),
        velocity=np.asarray(vel, np.float64),
        effort=np.asarray(eff, np.float64),
    )
    return bytes(TS.serialize_cdr(msg, JOINT_STATE))


def float_array(values: list[float], labels: list[str]) -> bytes:
    types = TS.types
    dim = types["std_msgs/msg/MultiArrayDimension"]
    dims = [dim(label=lab, size=len(values), stride=len(values)) for lab in labels]
    msg = types[FLOAT64_MULTI_ARRAY](
        layout=types["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0), data=np.asarray(values, np.float64)
    )
    return bytes(TS.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))


def write_bag(path: Path, messages: dict[str, tuple[str, list[tuple[int, bytes]]]], storage: str = "mcap") -> None:
    """Independent of RawBagWriter: the plain rosbags Writer."""
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        for topic, (msgtype, items) in messages.items():
            conn = writer.add_connection(topic, msgtype, typestore=TS)
            for t_ns, data in items:
                writer.write(conn, t_ns, data)


def sample_bag(path: Path, n: int = 50, storage: str = "mcap") -> dict[str, Any]:
    """A bag with a 2-joint JointState topic and a command topic; returns what was written."""
    names = ["valve", "spring"]
    stamps = [T0_NS + i * 1_000_000 for i in range(n)]
    recv = [s + 150_000 + 7 * i for i, s in enumerate(stamps)]
    pos = [[0.001 * i, -0.5 * i] for i in range(n)]
    vel = [[1.0 + i, 2.0 - i] for i in range(n)]
    eff = [[0.25 * i, 0.0] if i % 2 == 0 else [] for i in range(n)]  # odd messages carry no effort
    js = [(r, joint_state(s, names, p, v, e)) for r, s, p, v, e in zip(recv, stamps, pos, vel, eff, strict=True)]
    cmd_recv = [T0_NS + i * 2_000_000 + 300_000 for i in range(n // 2)]
    cmd_vals = [[float(i), -float(i)] for i in range(n // 2)]
    cmds = [(t, float_array(v, ["volts"])) for t, v in zip(cmd_recv, cmd_vals, strict=True)]
    write_bag(path, {"/joint_states": (JOINT_STATE, js), "/controller/commands": (FLOAT64_MULTI_ARRAY, cmds)}, storage)
    return {"names": names, "stamps": stamps, "recv": recv, "pos": pos, "vel": vel, "eff": eff,
            "cmd_recv": cmd_recv, "cmd_vals": cmd_vals}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_joint_state_round_trip(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    ref = sample_bag(bag, storage=storage)
    js = read_joint_states(bag)
    assert isinstance(js, JointStateSeries)
    assert js.names == ("valve", "spring")
    assert len(js) == 50
    np.testing.assert_array_equal(js.t_stamp_ns, ref["stamps"])
    np.testing.assert_array_equal(js.t_recv_ns, ref["recv"])
    np.testing.assert_array_equal(js.position, ref["pos"])
    np.testing.assert_array_equal(js.velocity, ref["vel"])
    assert np.isnan(js.effort[1::2]).all()
    np.testing.assert_array_equal(js.effort[0::2], ref["eff"][0::2])
    # seconds are the same instants: 1 ms apart, receive 150 us (+7 ns per message) after the stamp
    np.testing.assert_allclose(np.diff(js.t_stamp_s), 1e-3, atol=1e-6)
    np.testing.assert_allclose(js.t_recv_s - js.t_stamp_s, 150e-6 + 7e-9 * np.arange(50), atol=1e-6)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_float_array_round_trip_and_listing(tmp_path: Path, storage: str) -> None:
    bag = tmp_path / "bag"
    ref = sample_bag(bag, storage=storage)
    cmd = read_float_arrays(bag, "/controller/commands")
    assert isinstance(cmd, FloatArraySeries)
    assert cmd.labels == ("volts",)
    assert cmd.sizes == (2,)
    np.testing.assert_array_equal(cmd.t_recv_ns, ref["cmd_recv"])
    np.testing.assert_array_equal(cmd.data, ref["cmd_vals"])
    topics = list_topics(bag)
    assert {k: (v.msgtype, v.count) for k, v in topics.items()} == {
        "/joint_states": (JOINT_STATE, 50),
        "/controller/commands": (FLOAT64_MULTI_ARRAY, 25),
    }


def test_read_topics_one_pass_matches_single_reads(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    sample_bag(bag)
    both = read_topics(bag, ["/controller/commands", "/joint_states"])
    assert list(both) == ["/controller/commands", "/joint_states"]
    single = read_topic(bag, "/joint_states")
    assert isinstance(single, JointStateSeries)
    np.testing.assert_array_equal(both["/joint_states"].t_recv_ns, single.t_recv_ns)


def test_ragged_float_arrays_are_nan_padded(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    rows = [[1.0, 2.0, 3.0], [], [4.0]]
    write_bag(bag, {"/d": (FLOAT64_MULTI_ARRAY, [(T0_NS + i, float_array(r, [])) for i, r in enumerate(rows)])})
    d = read_float_arrays(bag, "/d")
    assert d.data.shape == (3, 3)
    assert d.labels == ()
    np.testing.assert_array_equal(d.data[0], [1.0, 2.0, 3.0])
    assert np.isnan(d.data[1]).all()
    assert d.data[2, 0] == 4.0 and np.isnan(d.data[2, 1:]).all()


def test_missing_topic_is_a_clear_error(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    sample_bag(bag)
    with pytest.raises(BagError, match=r"/reference not recorded; topics present: /controller/commands, /joint_states"):
        read_topic(bag, "/reference")
    with pytest.raises(BagError, match="not sensor_msgs/msg/JointState"):
        read_joint_states(bag, "/controller/commands")
    with pytest.raises(BagError, match="does not exist"):
        list_topics(tmp_path / "nowhere")


def test_samples_of_other_joints_are_left_out_and_counted(tmp_path: Path) -> None:
    """Another publisher on the topic (a foreign node's JointState, first or later) never lands in the plant's
    series: the samples naming other joints than those asked (else the first message's) are counted apart."""
    bag = tmp_path / "bag"
    msgs = [(T0_NS + k, joint_state(T0_NS + k, ["not_a_joint"] if k % 3 == 0 else ["valve"], [float(k)], [], []))
            for k in range(9)]
    write_bag(bag, {"/joint_states": (JOINT_STATE, msgs)})
    plant = read_joint_states(bag, names=["valve"])
    assert plant.names == ("valve",) and plant.foreign == 3 and plant.foreign_names == (("not_a_joint",),)
    np.testing.assert_array_equal(plant.position[:, 0], [1, 2, 4, 5, 7, 8])
    first = read_joint_states(bag)  # without names: the first message's joints
    assert first.names == ("not_a_joint",) and first.foreign == 6 and len(first) == 3


def test_raw_writer_round_trip_with_qos(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    best_effort = make_qos(reliability=2, durability=2, depth=0, deadline_ns=2**63 - 1)
    payloads = [float_array([float(i)], ["newton_metres"]) for i in range(10)]
    with RawBagWriter(bag) as writer:
        conn = writer.add_topic("/c", FLOAT64_MULTI_ARRAY, [best_effort])
        for i, data in enumerate(payloads):
            writer.write(conn, T0_NS + i, data)
        assert writer.n_written == 10
    assert writer.close() == {"/c": 10}  # idempotent, counts kept
    # the bytes come back exactly, the decoded values too
    got = list(read_messages(bag, "/c"))
    assert [t for t, _ in got] == [T0_NS + i for i in range(10)]
    assert [float(m.data[0]) for _, m in got] == [float(i) for i in range(10)]
    with Reader(bag) as reader:
        raw = [data for _, _, data in reader.messages()]
    (qos,) = offered_qos(bag)["/c"]
    assert raw == payloads
    assert qos.reliability.name == "BEST_EFFORT" and qos.durability.name == "VOLATILE"
    assert (qos.deadline.sec, qos.deadline.nsec) == (9223372036, 854775807)
    assert check_bag(bag, ["/c"]).ok


def test_raw_writer_refusals(tmp_path: Path) -> None:
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="exists already"):
        RawBagWriter(tmp_path / "exists")
    with pytest.raises(BagError, match="storage 'rosbag1' unknown"):
        RawBagWriter(tmp_path / "x", storage="rosbag1")
    with RawBagWriter(tmp_path / "b") as writer:
        with pytest.raises(BagError, match="no definition"):
            writer.add_topic("/t", "my_pkg/msg/Nothing")
        writer.add_topic("/t", FLOAT64_MULTI_ARRAY)
        with pytest.raises(BagError, match="already in bag"):
            writer.add_topic("/t", FLOAT64_MULTI_ARRAY)


def test_check_bag_whole_and_missing(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    sample_bag(bag)
    report = check_bag(bag, ["/joint_states", "/controller/commands"])
    assert report.ok, report.summary()
    assert report.message_count == 75
    # first log time: JointState 0 (stamp + 150 us); last: JointState 49 (49 ms + 150 us + 343 ns)
    assert report.duration_s == pytest.approx(49e-3 + 343e-9, abs=2e-9)
    assert "whole" in report.summary()
    missing = check_bag(bag, ["/joint_states", "/reference"])
    assert not missing.ok
    assert any("/reference missing" in p for p in missing.problems)
    assert "NOT whole" in missing.summary()
    empty = check_bag(bag, ["/controller/commands"], min_messages=100)
    assert any("25 messages, < 100" in p for p in empty.problems)


def test_check_bag_reports_broken_bags(tmp_path: Path) -> None:
    assert "does not exist" in check_bag(tmp_path / "nowhere").problems[0]
    # a writer that never closed: storage file without index, no metadata.yaml
    unclosed = tmp_path / "unclosed"
    writer = Writer(unclosed, version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection("/c", FLOAT64_MULTI_ARRAY, typestore=TS)
    writer.write(conn, T0_NS, float_array([1.0], []))
    report = check_bag(unclosed, ["/c"])
    assert not report.ok and "metadata.yaml" in report.problems[0]
    # a storage file cut in half after a clean close
    cut = tmp_path / "cut"
    sample_bag(cut, n=400)
    (mcap,) = cut.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    assert not check_bag(cut, ["/joint_states"]).ok
