"""The records in a bag name their fields: the recorder's path writes them as smc_msgs types whose schemas the
bag holds, a reader that knows nothing of the project (the mcap reader, the embedded schema text, rosbags'
deserializer) finds every field by name, and the project reads bags of both forms into the same series.

Fast tier: no ROS process. The wire messages are the CDR bytes the nodes publish (a Float64MultiArray with the
layouts of smc_msgs_py.layouts), written through the recorder's own callback (recording.message_writer).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from smc_control import bags, recording
from smc_control.bag_records import FLOAT64_MULTI_ARRAY, converter_for
from smc_control.bag_writer import RawBagWriter
from smc_control.controller_loop import CONTROLLER_FAULTS
from smc_msgs_py.conversions import command_dims, pack_record
from smc_msgs_py.faults import input_faults_layout
from smc_msgs_py.layouts import GAIN_PREFIX, RecordLayout, controller_state_layout, plant_diagnostics_layout

TS = bags.jazzy_typestore()
T0_NS = 1_765_000_000_123_456_789
N = 40
GAINS = ("k1", "k2")
STATE = controller_state_layout(1, 1, GAINS)
DIAG = plant_diagnostics_layout(1)
FAULTS = input_faults_layout(CONTROLLER_FAULTS)
TOPICS = {"/controller/state": STATE, "/plant/diagnostics": DIAG, "/controller/input_faults": FAULTS}
SWITCHED = controller_state_layout(1, 1, ("k1", "k2", "alpha"))
"""The controller's records after a law change: other gains, so another layout (and its own plan of bytes)."""


def wire(dims: list[tuple[str, int, int]], values: list[float]) -> bytes:
    types = TS.types
    layout = types["std_msgs/msg/MultiArrayLayout"](
        dim=[types["std_msgs/msg/MultiArrayDimension"](label=lab, size=size, stride=stride)
             for lab, size, stride in dims], data_offset=0)
    msg = types[FLOAT64_MULTI_ARRAY](layout=layout, data=np.asarray(values, np.float64))
    return bytes(TS.serialize_cdr(msg, FLOAT64_MULTI_ARRAY))


def record(layout: RecordLayout, i: int) -> bytes:
    """Message i of a record topic: stamp_s the i-th sample, every other value distinct (NaN now and then)."""
    values = pack_record(layout, {"stamp_s": (T0_NS + i * 1_000_000) / 1e9})
    values[1:] = [np.nan if (i + k) % 7 == 0 else 1000.0 * i + k for k in range(1, layout.size)]
    return wire(layout.dims(), values)


def messages() -> dict[str, list[tuple[int, bytes]]]:
    """The wire messages of each topic, by receive time; the command stamped with the sample it answers, and a
    plain command as `ros2 topic pub` sends it."""
    out = {topic: [(T0_NS + i * 1_000_000 + 200_000,
                    record(SWITCHED if layout is STATE and i >= N // 2 else layout, i)) for i in range(N)]
           for topic, layout in TOPICS.items()}
    out["/controller/commands"] = [
        (T0_NS + i * 1_000_000 + 300_000, wire(command_dims("voltage", 1, T0_NS + i * 1_000_000), [0.25 * i]))
        for i in range(N)] + [(T0_NS + N * 1_000_000, wire([], [1.5]))]
    return out


def write(path: Path, converted: bool) -> dict[str, list[int]]:
    """A bag of :func:`messages` as the recorder writes it now (``converted``) or wrote it before (as it came)."""
    counts = {}
    with RawBagWriter(path) as bag:
        for topic, items in messages().items():
            convert = converter_for(topic, FLOAT64_MULTI_ARRAY, bag.typestore) if converted else None
            conn = bag.add_topic(topic, convert.msgtype if convert else FLOAT64_MULTI_ARRAY)
            malformed = recording.Malformed(lambda _: None)
            on_message = recording.message_writer(bag.write, iter([t for t, _ in items]).__next__, conn,
                                                  recording.Oversized(1 << 20, lambda _: None), convert, malformed)
            for _, data in items:
                on_message(data)
            counts[topic] = [len(items), sum(n for n, _ in malformed.by_topic.values())]
    return counts


@pytest.fixture(scope="module")
def bags_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("records")
    write(root / "old", converted=False)
    assert write(root / "new", converted=True) == {t: [len(m), 0] for t, m in messages().items()}
    return root


def _schema_types(name: str, text: str) -> dict[str, Any]:
    """The types a ros2msg schema defines: the first section is ``name``, each other one after ``MSG: pkg/Name``."""
    sections = text.split("=" * 80 + "\n")
    types = dict(get_types_from_msg(sections[0], name))
    for section in sections[1:]:
        head, _, body = section.partition("\n")
        pkg, typ = head.removeprefix("MSG: ").split("/")
        types.update(get_types_from_msg(body, f"{pkg}/msg/{typ}"))
    return types


def _leaves(msg: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf of a deserialized message by its path (arrays of messages by index)."""
    out: dict[str, Any] = {}
    for name in msg.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        value = getattr(msg, name)
        if hasattr(value, "__dataclass_fields__"):
            out.update(_leaves(value, f"{prefix}{name}."))
        elif isinstance(value, list):
            for i, item in enumerate(value):
                out.update(_leaves(item, f"{prefix}{name}[{i}]."))
        else:
            out[prefix + name] = value
    return out


def test_a_reader_without_the_project_finds_every_record_field_by_name(bags_dir: Path) -> None:
    path = next((bags_dir / "new").glob("*.mcap"))
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        chunks = summary.chunk_indexes
        distro = {m.name: m.metadata for m in reader.iter_metadata()}["rosbag2"]["ROS_DISTRO"]
        store = get_typestore(Stores.EMPTY)
        seen: dict[str, list[dict[str, Any]]] = {}
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            if schema.name not in store.fielddefs:
                store.register(_schema_types(schema.name, schema.data.decode()))
            seen.setdefault(channel.topic, []).append(
                {"type": schema.name, **_leaves(store.deserialize_cdr(message.data, schema.name))})
    assert distro == "jazzy" and chunks and {c.compression for c in chunks} == {"zstd"}
    state, diag, faults, cmds = (seen[t] for t in ("/controller/state", "/plant/diagnostics",
                                                   "/controller/input_faults", "/controller/commands"))
    assert [len(v) for v in (state, diag, faults, cmds)] == [N, N, N, N + 1]
    for topic, layout in TOPICS.items():
        first = seen[topic][0]
        assert first["type"].startswith("smc_msgs/msg/")
        # no anonymous array: no data/layout, every field of the wire record under its own name, one value per
        # joint or input (J = M = 1 here)
        assert not any(k.startswith(("data", "layout")) for k in first), topic
        names = {k.split("[")[0].split(".")[0] for k in first} - {"type"}
        wire_names = set(layout.names()) - {"stamp_s"}
        if topic == "/controller/state":
            wire_names = {n for n in wire_names if not n.startswith(GAIN_PREFIX)} | {"gains"}
            assert [first[f"gains[{i}].name"] for i in range(2)] == list(GAINS)
        if topic == "/controller/input_faults":
            wire_names = {"total", "faults"}
            assert [first[f"faults[{i}].reason"] for i in range(len(CONTROLLER_FAULTS))] == list(CONTROLLER_FAULTS)
        assert names == wire_names | {"header"}, topic
        for k, v in first.items():
            assert not isinstance(v, np.ndarray) or v.size == 1, (topic, k)
        stamps = [r["header.stamp.sec"] * 10**9 + r["header.stamp.nanosec"] for r in seen[topic]]
        assert np.all(np.abs(np.array(stamps) - (T0_NS + np.arange(N) * 1_000_000)) < 300), topic
    # the command: the sample it answers in header.stamp, exactly; the plain one names none
    assert [c["header.stamp.sec"] * 10**9 + c["header.stamp.nanosec"] for c in cmds] == \
        [T0_NS + i * 1_000_000 for i in range(N)] + [0]
    assert cmds[3]["type"] == "smc_msgs/msg/Command" and float(cmds[3]["data"][0]) == 0.75


def test_bags_before_and_after_read_the_same(bags_dir: Path) -> None:
    topics = list(messages())
    old = bags.read_topics(bags_dir / "old", topics)
    new = bags.read_topics(bags_dir / "new", topics)
    assert {t: s.msgtype for t, s in bags.list_topics(bags_dir / "new").items()} == {
        "/controller/state": "smc_msgs/msg/ControllerState", "/plant/diagnostics": "smc_msgs/msg/PlantDiagnostics",
        "/controller/input_faults": "smc_msgs/msg/InputFaults", "/controller/commands": "smc_msgs/msg/Command"}
    for topic in topics:
        a, b = old[topic], new[topic]
        assert isinstance(a, bags.FloatArraySeries) and isinstance(b, bags.FloatArraySeries)
        assert (a.labels, a.sizes) == (b.labels, b.sizes), topic
        np.testing.assert_array_equal(a.t_recv_ns, b.t_recv_ns)
        np.testing.assert_array_equal(a.data, b.data, err_msg=topic)  # NaN where NaN, stamps bit-exact
    for topic in TOPICS:  # message by message, each by its own fields (the gains of the law then in force)
        a_recs, b_recs = ([r for _, r in bags.read_records(bags_dir / d, topic)] for d in ("old", "new"))
        assert [list(r) for r in a_recs] == [list(r) for r in b_recs], topic
        for x, y in zip(a_recs, b_recs, strict=True):
            for name in x:
                np.testing.assert_array_equal(x[name], y[name], err_msg=f"{topic} {name}")
    states = [r for _, r in bags.read_records(bags_dir / "new", "/controller/state")]
    assert "gain:alpha" not in states[0] and "gain:alpha" in states[-1]
    pick = {"stamp_s", "command", "gain:k2"}
    a, b = (bags.read_topics(bags_dir / d, ["/controller/state"], fields={"/controller/state": pick})
            ["/controller/state"] for d in ("old", "new"))
    assert isinstance(a, bags.FloatArraySeries) and isinstance(b, bags.FloatArraySeries)
    assert a.labels == b.labels == ("stamp_s", "command", "gain:k2")
    np.testing.assert_array_equal(a.data, b.data)


def test_a_message_that_is_not_its_record_is_refused_and_counted(tmp_path: Path) -> None:
    with RawBagWriter(tmp_path / "bag") as bag:
        convert = converter_for("/ns/plant/diagnostics", FLOAT64_MULTI_ARRAY, bag.typestore)
        assert convert is not None
        conn = bag.add_topic("/ns/plant/diagnostics", convert.msgtype)
        malformed = recording.Malformed(lambda _: None)
        on_message = recording.message_writer(bag.write, lambda: T0_NS, conn,
                                              recording.Oversized(1 << 20, lambda _: None), convert, malformed)
        on_message(wire([], [1.0, 2.0]))                                    # an anonymous array
        on_message(wire([("stamp_s", 1, 0), ("event", 1, 5)], [1.0, 2.0]))  # a stride that is no offset
        on_message(record(DIAG, 0))
        assert bag.counts() == {"/ns/plant/diagnostics": 1}
        records = recording.fault_records(bag, recording.Oversized(1 << 20, lambda _: None), malformed)
    assert [(r["fault"], r["topic"], r["refused"]) for r in records] == [
        ("record_malformed", "/ns/plant/diagnostics", 2)]
    assert records[0]["first"] == "the layout covers 0 values, the message has 2"
