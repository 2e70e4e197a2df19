"""rosbag2 bags without ROS: list topics, read topics into arrays, check a bag is whole; the names bags share.

Everything here runs on plain Python with ``rosbags`` (no rclpy): ``smc run`` / ``smc analyze`` read what the
recorder wrote (:class:`smc_control.bag_writer.RawBagWriter`); the arrays are filled one message at a time
(:mod:`smc_control.bag_arrays`).

Choices made here:

- Reading accepts MCAP and sqlite3 rosbag2 folders (and ROS 1 bag files) through ``rosbags.highlevel.AnyReader``,
  with the message definitions of the Jazzy typestore of ``rosbags`` (:func:`jazzy_typestore`): MCAP chunks
  compressed (zstd, lz4) or not, in one storage file or several (a split bag: ``metadata.yaml`` lists them, and
  they are read one after the other as one bag).
- Times are kept in integer nanoseconds (``*_ns``, exact) and also given as float seconds (``*_s``) on the same
  absolute (Unix epoch) scale. A float64 at about 1.8e9 s resolves about 0.24 us, far below the 1 ms period of the
  loops recorded here; subtract an origin in ``*_ns`` first where sub-microsecond work matters.
- ``t_recv`` is the bag's log time: when the recorder received the message. ``t_stamp`` is the message's own
  ``header.stamp`` (JointState only).
- A float array field a message leaves empty (a JointState without effort, say) becomes a row of NaN, and a
  Float64MultiArray shorter than the longest one on its topic is padded with NaN, so every series is a
  rectangular float64 matrix of shape (messages, columns).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
from collections.abc import Collection, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import Connection, ConnectionExtRosbag2, Qos
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from smc_msgs_py.errors import SmcError

__all__ = [
    "BUDGET_REACHED_EXIT",
    "FLOAT64_MULTI_ARRAY",
    "JOINT_STATE",
    "MESSAGE_RECORD_BYTES",
    "RECORDER_FAULTS_TOPIC",
    "STORAGE_FAILED_EXIT",
    "BagBudgetError",
    "BagError",
    "BagReport",
    "BagStorageError",
    "FloatArraySeries",
    "JointStateSeries",
    "TopicSummary",
    "check_bag",
    "held_open",
    "jazzy_typestore",
    "list_topics",
    "offered_qos",
    "open_bag",
    "read_float_arrays",
    "read_joint_states",
    "read_messages",
    "read_recorder_faults",
    "read_records",
    "read_topic",
    "read_topics",
    "release",
]

JOINT_STATE = "sensor_msgs/msg/JointState"
FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
STRING = "std_msgs/msg/String"
RECORDER_FAULTS_TOPIC = "~/faults"
"""What the recorder refused (``/recorder/faults`` for the node ``recorder``), written by the recorder itself:
``std_msgs/msg/String``, one JSON object a message (:func:`read_recorder_faults`)."""
NS_PER_S = 1_000_000_000

_TYPESTORE: Typestore | None = None


class BagError(SmcError, ValueError):
    """A bag cannot be written or read, or does not hold what was asked for."""


STORAGE_FAILED_EXIT = 3
"""Exit code of a recorder whose storage failed (:class:`BagStorageError`)."""
BUDGET_REACHED_EXIT = 4
"""Exit code of a recorder that stopped at its bag budget (:class:`BagBudgetError`); the bag is whole."""
MESSAGE_RECORD_BYTES = 47
"""What the MCAP storage adds to a message's payload: its record (opcode, length, channel, sequence, log and
publish times: 31 bytes) and its entry in the chunk's message index (16 bytes)."""


class BagBudgetError(BagError):
    """The bag reached the size it was allowed (``max_bytes``): the writer takes no more messages. Unlike a storage
    failure, the bag is closed whole (summary and ``metadata.yaml``)."""


class BagStorageError(BagError):
    """Writing the bag's storage failed (a full disk, an I/O error): recording cannot go on.

    The writer is then *abandoned*: :meth:`smc_control.bag_writer.RawBagWriter.close` writes neither summary nor
    ``metadata.yaml`` (that would fail the same way); what is on disk is what ``smc bag repair`` restores."""


def jazzy_typestore() -> Typestore:
    """The ROS 2 Jazzy message definitions of ``rosbags`` and the project's ``smc_msgs`` record types (built once,
    then shared)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        from smc_control.bag_records import register

        store = get_typestore(Stores.ROS2_JAZZY)
        register(store)  # and the project's records as the recorder writes them (smc_msgs)
        _TYPESTORE = store
    return _TYPESTORE


# --------------------------------------------------------------------------------------------------------------
# Reading


@dataclasses.dataclass(frozen=True)
class TopicSummary:
    """One topic of a bag: its message type and message count (from the bag's index)."""

    topic: str
    msgtype: str
    count: int


@dataclasses.dataclass(frozen=True)
class JointStateSeries:
    """A ``sensor_msgs/msg/JointState`` topic as arrays; N messages, J joints.

    ``t_stamp_*``: header stamps; ``t_recv_*``: receive (log) times; both Unix epoch. ``position``, ``velocity``,
    ``effort``: (N, J) float64 in the joints' SI units (rad or m; rad/s or m/s; N m or N), NaN where a message left
    the field empty.
    """

    topic: str
    names: tuple[str, ...]
    t_stamp_ns: NDArray[np.int64]
    t_recv_ns: NDArray[np.int64]
    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    effort: NDArray[np.float64]
    foreign: int = 0
    """Messages left out: they named other joints than ``names`` (another publisher on the topic)."""
    foreign_names: tuple[tuple[str, ...], ...] = ()
    """The first few other joint lists seen (each cut to 5 names)."""

    @property
    def t_stamp_s(self) -> NDArray[np.float64]:
        """Header stamps (s, Unix epoch)."""
        return self.t_stamp_ns / NS_PER_S

    @property
    def t_recv_s(self) -> NDArray[np.float64]:
        """Receive (log) times (s, Unix epoch)."""
        return self.t_recv_ns / NS_PER_S

    def __len__(self) -> int:
        return int(self.t_recv_ns.shape[0])


@dataclasses.dataclass(frozen=True)
class FloatArraySeries:
    """A ``std_msgs/msg/Float64MultiArray`` topic as arrays; N messages of up to K values.

    ``data`` is (N, K) float64, rows shorter than K padded with NaN; ``labels`` and ``sizes`` are the layout's
    dimension labels and sizes as the first message gives them (the project's layouts name the unit or the
    columns there).
    """

    topic: str
    t_recv_ns: NDArray[np.int64]
    data: NDArray[np.float64]
    labels: tuple[str, ...]
    sizes: tuple[int, ...]

    @property
    def t_recv_s(self) -> NDArray[np.float64]:
        """Receive (log) times (s, Unix epoch)."""
        return self.t_recv_ns / NS_PER_S

    def __len__(self) -> int:
        return int(self.t_recv_ns.shape[0])


def _reader_error(path: Path, err: BaseException) -> BagError:
    text = str(err) or type(err).__name__
    if path.is_dir() and not (path / "metadata.yaml").exists():
        text = f"no metadata.yaml (was the recorder stopped before it closed the bag?): {text}"
    if path.is_dir():
        text += f" (`smc bag repair {path}` checks the bag and repairs it)"
    return BagError(f"cannot open bag {path}: {text}")


_HELD: dict[Path, AnyReader] = {}
"""Readers kept open by :func:`held_open`, by absolute path."""
_HELD_SERIES: dict[tuple[Path, str, frozenset[str] | tuple[str, ...] | None], JointStateSeries | FloatArraySeries] = {}
"""Series :func:`read_topics` read under :func:`held_open`, by (absolute path, topic)."""


@contextmanager
def held_open(path: str | Path) -> Iterator[None]:
    """Within the block, every read of the bag at ``path`` shares one open reader (:func:`open_bag` opens it once:
    rosbags parses ``metadata.yaml`` and the storage's summary at every open), and each topic
    :func:`read_topics` reads is deserialized once (a later read gets the same arrays: do not change them). What
    ``smc run`` does when it has stopped the nodes: it checks the bag, then reads the plant's timing and the metrics
    from it. The bag must not change meanwhile. A bag that does not open raises :class:`BagError` on entry."""
    key = Path(path).absolute()
    if key in _HELD:
        yield
        return
    with open_bag(key) as reader:
        _HELD[key] = reader
        try:
            yield
        finally:
            del _HELD[key]
            for k in [k for k in _HELD_SERIES if k[0] == key]:
                del _HELD_SERIES[k]


def release(path: str | Path, topic: str) -> None:
    """Drop what :func:`held_open` keeps of ``topic`` (a reader that has copied what it needs frees its arrays)."""
    key = Path(path).absolute()
    for k in [k for k in _HELD_SERIES if k[0] == key and k[1] == topic]:
        del _HELD_SERIES[k]


@contextmanager
def open_bag(path: str | Path) -> Iterator[AnyReader]:
    """An open ``rosbags`` AnyReader on a rosbag2 folder (MCAP or sqlite3) or a ROS 1 bag file (the one
    :func:`held_open` holds, if it holds this bag).

    Errors (no such path, no metadata, unreadable storage) become :class:`BagError` with the path in the message.
    """
    path = Path(path)
    held = _HELD.get(path.absolute())
    if held is not None:
        yield held
        return
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    try:
        reader = AnyReader([path], default_typestore=jazzy_typestore())
        reader.open()
    except Exception as err:  # AnyReaderError, OSError, YAML and storage errors
        raise _reader_error(path, err) from None
    try:
        yield reader
    finally:
        reader.close()


def _summaries(reader: AnyReader) -> dict[str, TopicSummary]:
    return {
        name: TopicSummary(name, info.msgtype or "", int(info.msgcount)) for name, info in reader.topics.items()
    }


def list_topics(path: str | Path) -> dict[str, TopicSummary]:
    """Topics of a bag with their types and message counts, by topic name."""
    with open_bag(path) as reader:
        return _summaries(reader)


def offered_qos(path: str | Path) -> dict[str, list[Qos]]:
    """The QoS profiles the publishers of each topic offered, as the recorder stored them (rosbag2 bags)."""
    with open_bag(path) as reader:
        out: dict[str, list[Qos]] = {}
        for conn in reader.connections:
            if isinstance(conn.ext, ConnectionExtRosbag2):
                out.setdefault(conn.topic, []).extend(conn.ext.offered_qos_profiles)
        return out


def _connections(reader: AnyReader, path: Path, topics: Collection[str]) -> list[Connection]:
    present = {c.topic for c in reader.connections}
    missing = [t for t in topics if t not in present]
    if missing:
        have = ", ".join(sorted(present)) or "none"
        raise BagError(f"bag {path}: topic(s) {', '.join(missing)} not recorded; topics present: {have}")
    return [c for c in reader.connections if c.topic in topics]


def read_messages(path: str | Path, topic: str) -> Iterator[tuple[int, Any]]:
    """Deserialized messages of one topic, in log-time order, as ``(t_recv_ns, message)`` pairs."""
    path = Path(path)
    with open_bag(path) as reader:
        conns = _connections(reader, path, [topic])
        for conn, t_ns, raw in reader.messages(connections=conns):
            yield t_ns, reader.deserialize(raw, conn.msgtype)


def read_records(path: str | Path, topic: str) -> Iterator[tuple[int, dict[str, NDArray[np.float64]]]]:
    """Each record of a record topic (``/controller/state``, ``/plant/diagnostics``, ``~/input_faults``) as
    ``(t_recv_ns, {field: values})``, each message by its own fields (the gains of the law then in force),
    whether the bag holds it as its named ``smc_msgs`` type or as the wire's ``Float64MultiArray``."""
    from smc_control.bag_records import record_fields

    path = Path(path)
    with open_bag(path) as reader:
        for conn, t_ns, raw in reader.messages(connections=_connections(reader, path, [topic])):
            yield t_ns, record_fields(reader.deserialize(raw, conn.msgtype), conn.msgtype)


def read_recorder_faults(path: str | Path, namespace: str = "/") -> list[dict[str, Any]]:
    """The recorder's records of what it refused (budget reached, oversized messages), ``[]`` when none: the
    JSON objects of ``/recorder/faults`` (``/NS/recorder/faults`` for a bench in namespace NS)."""
    topic = "/recorder/faults" if namespace in ("", "/") else f"{namespace.rstrip('/')}/recorder/faults"
    if topic not in list_topics(path):
        return []
    out = []
    for _, msg in read_messages(path, topic):
        with contextlib.suppress(ValueError):
            record = json.loads(str(msg.data))
            if isinstance(record, dict):
                out.append(record)
    return out



def read_topics(path: str | Path, topics: Iterable[str], fields: Mapping[str, Collection[str]] | None = None,
                joints: Mapping[str, Sequence[str]] | None = None) -> dict[str, JointStateSeries | FloatArraySeries]:
    """Several topics in one pass over the bag, each as a series by its type.

    Supported types: ``sensor_msgs/msg/JointState`` (-> :class:`JointStateSeries`),
    ``std_msgs/msg/Float64MultiArray`` and the ``smc_msgs`` records and command the recorder writes
    (:mod:`smc_control.bag_records`; -> :class:`FloatArraySeries`, the same labels, sizes and values as the wire
    record's, so a bag recorded before reads the same); use :func:`read_messages` for others.
    A topic not in the bag, or of another type, raises :class:`BagError` naming it. ``fields`` (by topic, for
    Float64MultiArray topics) keeps only the layout's dimensions of those labels (``labels``/``sizes`` then
    name only them): a reader that needs a few columns of a wide record does not hold the others. ``joints`` (by
    topic, for JointState topics) are the joint names of the samples to keep (the plant's); without it, those of
    the first message. A message naming other joints (another publisher on the topic) is left out and counted in
    the series' ``foreign``.

    Memory: each message is deserialized, its values copied into arrays preallocated for the count the bag's
    index gives, and dropped, so a read holds the arrays it returns and one storage chunk, whatever the bag's
    length.
    """
    # the accumulators build this module's series: imported here, as that module imports this one
    from smc_control.bag_arrays import ACCUMULATORS, FloatArrayAccumulator, JointStateAccumulator

    path = Path(path)
    wanted = list(dict.fromkeys(topics))
    picks: dict[str, frozenset[str] | tuple[str, ...] | None] = {
        t: (frozenset(fields[t]) if fields and t in fields else tuple(joints[t]) if joints and t in joints else None)
        for t in wanted}
    key = path.absolute()
    held = key in _HELD
    done = {t: _HELD_SERIES[(key, t, picks[t])] for t in wanted if held and (key, t, picks[t]) in _HELD_SERIES}
    if len(done) == len(wanted):
        return done
    with open_bag(path) as reader:
        conns = _connections(reader, path, [t for t in wanted if t not in done])
        counts = {name: info.count for name, info in _summaries(reader).items()}
        accs: dict[str, JointStateAccumulator | FloatArrayAccumulator] = {}
        for conn in conns:
            kind = ACCUMULATORS.get(conn.msgtype)
            if kind is None:
                raise BagError(
                    f"bag {path}: topic {conn.topic} is {conn.msgtype}; arrays are read from "
                    f"{', '.join(ACCUMULATORS)} (use read_messages for other types)"
                )
            known = accs.get(conn.topic)
            if known is not None and (known.msgtype if isinstance(known, FloatArrayAccumulator) else JOINT_STATE) \
                    != conn.msgtype:
                raise BagError(f"bag {path}: topic {conn.topic} carries more than one message type")
            if known is None:
                n = counts.get(conn.topic, 0)
                pick = picks[conn.topic]
                if issubclass(kind, FloatArrayAccumulator):
                    accs[conn.topic] = kind(conn.topic, n, pick if isinstance(pick, frozenset) else None,
                                            msgtype=conn.msgtype)
                else:
                    accs[conn.topic] = JointStateAccumulator(conn.topic, n, pick if isinstance(pick, tuple) else None)
        for conn, t_ns, raw in reader.messages(connections=conns):
            accs[conn.topic].add(t_ns, reader.deserialize(raw, conn.msgtype))
    done.update((name, acc.result()) for name, acc in accs.items())
    if held:
        _HELD_SERIES.update(((key, name, picks[name]), series) for name, series in done.items())
    return {name: done[name] for name in wanted}


def read_topic(path: str | Path, topic: str) -> JointStateSeries | FloatArraySeries:
    """One topic as a series by its type (see :func:`read_topics`)."""
    return read_topics(path, [topic])[topic]


def read_joint_states(path: str | Path, topic: str = "/joint_states",
                      names: Sequence[str] | None = None) -> JointStateSeries:
    """A JointState topic as arrays: the samples naming ``names`` (else the first message's joints)."""
    series = read_topics(path, [topic], joints={topic: names} if names is not None else None)[topic]
    if not isinstance(series, JointStateSeries):
        raise BagError(f"bag {path}: topic {topic} is not {JOINT_STATE}")
    return series


def read_float_arrays(path: str | Path, topic: str) -> FloatArraySeries:
    """A Float64MultiArray topic as arrays."""
    series = read_topic(path, topic)
    if not isinstance(series, FloatArraySeries):
        raise BagError(f"bag {path}: topic {topic} is not {FLOAT64_MULTI_ARRAY}")
    return series


# --------------------------------------------------------------------------------------------------------------
# Checking


@dataclasses.dataclass(frozen=True)
class BagReport:
    """What :func:`check_bag` found. ``ok`` is true when ``problems`` is empty."""

    path: Path
    topics: dict[str, TopicSummary]
    problems: tuple[str, ...]
    duration_s: float
    message_count: int

    @property
    def ok(self) -> bool:
        return not self.problems

    def summary(self) -> str:
        """A few human-readable lines: verdict, duration, topics with counts and rates, problems."""
        head = f"bag {self.path}: " + ("whole" if self.ok else "NOT whole")
        lines = [f"{head}, {self.message_count} messages over {self.duration_s:.3f} s"]
        for t in self.topics.values():
            rate = t.count / self.duration_s if self.duration_s > 0 else math.nan
            lines.append(f"  {t.topic:<32} {t.msgtype:<36} {t.count:>8} msgs  {rate:9.1f} /s")
        lines += [f"  problem: {p}" for p in self.problems]
        return "\n".join(lines)


def check_bag(
    path: str | Path, required_topics: Iterable[str] = (), *, min_messages: int = 1, scan: bool = True
) -> BagReport:
    """Decide whether a bag is whole; never raises for a broken bag, it reports.

    Whole means: the folder opens (``metadata.yaml`` present, i.e. the writer closed it), every required topic is
    there with at least ``min_messages`` messages, and, with ``scan``, every message of the storage can be read and
    the counts read agree with the counts in the metadata (a truncated storage file fails this).
    """
    path = Path(path)
    problems: list[str] = []
    try:
        with open_bag(path) as reader:
            topics = _summaries(reader)
            total = int(reader.message_count)
            duration_s = reader.duration / NS_PER_S if total else 0.0
            for name in dict.fromkeys(required_topics):
                if name not in topics:
                    problems.append(f"required topic {name} missing (recorded: {', '.join(topics) or 'none'})")
                elif topics[name].count < min_messages:
                    problems.append(f"required topic {name} has {topics[name].count} messages, < {min_messages}")
            if scan:
                problems += _scan(reader, topics)
    except BagError as err:
        return BagReport(path, {}, (str(err),), 0.0, 0)
    return BagReport(path, topics, tuple(problems), duration_s, total)


def _scan(reader: AnyReader, topics: Mapping[str, TopicSummary]) -> list[str]:
    seen = dict.fromkeys(topics, 0)
    try:
        for conn, _, _ in reader.messages():
            seen[conn.topic] = seen.get(conn.topic, 0) + 1
    except Exception as err:  # storage-level corruption surfaces as assorted exception types
        return [f"storage unreadable after {sum(seen.values())} messages: {err or type(err).__name__}"]
    return [
        f"topic {name}: metadata says {topics[name].count} messages, storage holds {seen[name]}"
        for name in topics
        if seen.get(name, 0) != topics[name].count
    ]
