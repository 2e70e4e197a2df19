"""rosbag2 bags without ROS: write raw CDR messages, list topics, read topics into arrays, check a bag is whole.

Everything here runs on plain Python with ``rosbags`` (no rclpy): the recorder node hands it the bytes a
``raw=True`` subscription delivered, and ``smc run`` / ``smc analyze`` read the result back.

Choices made here:

- Bags are written as rosbag2 version 9 with the MCAP storage plugin (what Jazzy's ``ros2 bag record`` writes);
  message definitions and RIHS01 type hashes come from the Jazzy typestore of ``rosbags``. Reading accepts MCAP and
  sqlite3 rosbag2 folders (and ROS 1 bag files) through ``rosbags.highlevel.AnyReader``.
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
import time
from collections.abc import Callable, Collection, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
from numpy.typing import NDArray
from rosbags.highlevel import AnyReader
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer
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
    "RawBagWriter",
    "TopicSummary",
    "check_bag",
    "held_open",
    "jazzy_typestore",
    "list_topics",
    "make_qos",
    "offered_qos",
    "open_bag",
    "read_float_arrays",
    "read_joint_states",
    "read_messages",
    "read_recorder_faults",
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

_STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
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

    The writer is then *abandoned*: :meth:`RawBagWriter.close` writes neither summary nor ``metadata.yaml`` (that
    would fail the same way); what is on disk is what ``smc bag repair`` restores."""


def jazzy_typestore() -> Typestore:
    """The ROS 2 Jazzy message definitions of ``rosbags`` (built once, then shared)."""
    global _TYPESTORE
    if _TYPESTORE is None:
        _TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
    return _TYPESTORE


# --------------------------------------------------------------------------------------------------------------
# Writing


def _qos_time(duration_ns: int) -> QosTime:
    duration_ns = max(int(duration_ns), 0)
    return QosTime(duration_ns // NS_PER_S, duration_ns % NS_PER_S)


def make_qos(
    *,
    reliability: int,
    durability: int,
    history: int = QosHistory.UNKNOWN.value,
    depth: int = 0,
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: int = QosLiveliness.AUTOMATIC.value,
    liveliness_lease_duration_ns: int = 0,
    avoid_ros_namespace_conventions: bool = False,
) -> Qos:
    """A QoS profile as rosbag2 stores it in ``offered_qos_profiles``.

    The integer codes are the rmw enum values (the same numbers rclpy's ``QoSProfile`` policies carry):
    reliability 1 reliable / 2 best effort, durability 1 transient local / 2 volatile, history 1 keep last /
    2 keep all / 3 unknown (what discovery reports for a remote publisher). Durations are in nanoseconds; rmw's
    "infinite" (INT64_MAX ns) is stored as sec 9223372036, nsec 854775807, as rosbag2 does.
    """
    return Qos(
        QosHistory(history),
        int(depth),
        QosReliability(reliability),
        QosDurability(durability),
        _qos_time(deadline_ns),
        _qos_time(lifespan_ns),
        QosLiveliness(liveliness),
        _qos_time(liveliness_lease_duration_ns),
        bool(avoid_ros_namespace_conventions),
    )


class RawBagWriter:
    """Write already-serialized (CDR) messages into a new rosbag2 bag.

    ``path`` is the bag folder; it must not exist yet (rosbag2 never overwrites). Usage::

        with RawBagWriter(path) as bag:
            conn = bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
            bag.write(conn, t_recv_ns, cdr_bytes)

    ``close()`` writes ``metadata.yaml`` with the message counts; a bag whose writer never closed (a recorder
    killed with SIGKILL) has none and :func:`check_bag` says so.

    ``max_bytes`` bounds the bag: :attr:`bytes_written` counts each message's payload plus
    :data:`MESSAGE_RECORD_BYTES`, and the write that would take it past ``max_bytes`` is refused with
    :class:`BagBudgetError` (that one and every later one; the bag stays open for :meth:`close` to finish whole).
    ``on_near_budget`` is called once, by the write that takes :attr:`bytes_written` to ``near_fraction`` of
    ``max_bytes`` or past it.
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", typestore: Typestore | None = None,
                 max_bytes: int | None = None, near_fraction: float = 0.9,
                 on_near_budget: Callable[[int, int], None] | None = None) -> None:
        if storage not in _STORAGE:
            raise BagError(f"storage {storage!r} unknown; accepted: {', '.join(_STORAGE)}")
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        if self.path.exists():
            raise BagError(f"bag folder {self.path} exists already; rosbag2 bags are never overwritten")
        self._writer = Writer(self.path, version=9, storage_plugin=_STORAGE[storage])
        self._topics: dict[str, Connection] = {}
        self._open = False
        self._closed = False
        self.failure: BagStorageError | None = None
        """Set once a write to the storage failed (see :class:`BagStorageError`)."""
        self.n_written = 0
        """Messages written so far, all topics (cheap progress counter)."""
        self.bytes_written = 0
        """Bytes the messages written so far take in the storage (payload + :data:`MESSAGE_RECORD_BYTES` each)."""
        self.max_bytes = max_bytes
        self.full: BagBudgetError | None = None
        """Set once a write was refused at ``max_bytes``."""
        self.full_at_ns: int | None = None
        """When (Unix epoch, ns) that write came."""
        big = 1 << 62
        self._limit = big if max_bytes is None else int(max_bytes)
        self._near = big if max_bytes is None or on_near_budget is None else int(near_fraction * max_bytes)
        self._on_near = on_near_budget

    def open(self) -> RawBagWriter:
        """Create the bag folder and its storage file."""
        try:
            self._writer.open()
        except Exception as err:  # rosbags raises WriterError, the OS raises OSError
            raise BagError(f"cannot create bag {self.path}: {err}") from err
        self._open = True
        return self

    def knows(self, msgtype: str) -> bool:
        """Whether the typestore has a definition for ``msgtype`` (``pkg/msg/Name``)."""
        return msgtype in self.typestore.fielddefs

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> Connection:
        """Register a topic; returns the connection to pass to :meth:`write`."""
        if not self._open:
            raise BagError(f"bag {self.path} is not open")
        if topic in self._topics:
            raise BagError(f"topic {topic} is already in bag {self.path}")
        if not self.knows(msgtype):
            raise BagError(f"topic {topic}: message type {msgtype!r} has no definition in the Jazzy typestore")
        conn = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(offered_qos)
        )
        self._topics[topic] = conn
        return conn

    def write(self, connection: Connection, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message; ``timestamp_ns`` is its log (receive) time, Unix epoch (ns).

        :class:`BagStorageError` when the storage cannot take it (then and for every later call);
        :class:`BagBudgetError` when it would take the bag past ``max_bytes`` (likewise)."""
        if self.failure is not None:
            raise self.failure
        size = self.bytes_written + len(data) + MESSAGE_RECORD_BYTES
        if size > self._limit:
            raise self._budget_reached(len(data))
        try:
            self._writer.write(connection, timestamp_ns, data)
        except OSError as err:
            raise self._fail(err) from err
        self.n_written += 1
        self.bytes_written = size
        if size >= self._near:
            self._near = 1 << 62
            if self._on_near is not None:
                self._on_near(size, self._limit)

    def write_over_budget(self, connection: Connection, timestamp_ns: int, data: bytes | memoryview) -> None:
        """:meth:`write` that ignores ``max_bytes`` (the few bytes of a record of why the bag stopped)."""
        limit, self._limit = self._limit, 1 << 62
        try:
            self.write(connection, timestamp_ns, data)
        finally:
            self._limit = limit

    def write_records(self, topic: str, texts: Sequence[str]) -> None:
        """Write ``std_msgs/msg/String`` messages on ``topic`` (added if new), past any budget: the recorder's own
        records of what it refused."""
        conn = self._topics.get(topic) or self.add_topic(topic, STRING)
        msgclass = self.typestore.types[STRING]
        for text in texts:
            self.write_over_budget(conn, time.time_ns(), self.typestore.serialize_cdr(msgclass(data=text), STRING))

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` ran."""
        return self._closed

    def _budget_reached(self, size: int) -> BagBudgetError:
        if self.full is None:
            self.full_at_ns = time.time_ns()
            self.full = BagBudgetError(
                f"bag {self.path} reached its budget of {self.max_bytes} bytes (a message of {size} bytes more "
                f"would pass it) after {self.n_written} messages, {self.bytes_written} bytes")
            self._limit = -1  # every later write refused by the same comparison
        return self.full

    def _fail(self, err: OSError) -> BagStorageError:
        self.failure = BagStorageError(
            f"writing bag {self.path} failed ({err.strerror or err}) after {self.n_written} messages: recording "
            f"stopped; the bag has no metadata.yaml, `smc bag repair {self.path}` restores what was written")
        return self.failure

    def flush(self) -> bool:
        """Put what was written so far into the storage file, so that a killed writer loses nothing before it.

        MCAP: the pending chunk is closed (if it holds a message) and the file buffer handed to the OS; each
        closed chunk with its message index is then whole on disk and :mod:`smc_control.commands.bag` can recover
        it. sqlite3: the open transaction is committed. Not an ``fsync``: this bounds the loss when the process
        dies, not when the machine does. Returns whether anything was flushed. Reaches into the ``rosbags``
        0.11 storage writers (``McapWriter.chunk``/``close_chunk``/``bio``, ``Sqlite3Writer.conn``).
        """
        storage = getattr(self._writer, "storage", None)
        if not self._open or self._closed or storage is None or self.failure is not None:
            return False
        chunk = getattr(storage, "chunk", None)
        if chunk is not None:  # MCAP
            if not chunk.msgs:
                return False
            try:
                storage.close_chunk()
                storage.bio.flush()
            except OSError as err:
                raise self._fail(err) from err
            return True
        conn = getattr(storage, "conn", None)
        if conn is not None:  # sqlite3
            conn.commit()
            return True
        return False

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics and their message types."""
        return {name: conn.msgtype for name, conn in self._topics.items()}

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        by_id = self._writer.counts
        return {name: by_id[conn.id] for name, conn in self._topics.items()}

    def close(self) -> dict[str, int]:
        """Finish the storage file and write ``metadata.yaml``; returns the counts per topic. Idempotent."""
        counts = self.counts()
        if self._open and not self._closed and self.failure is not None:
            self._abandon()
        elif self._open and not self._closed:
            try:
                self._writer.close()
            except OSError as err:
                self._fail(err)
                self._abandon()
                raise self.failure from err  # type: ignore[misc]
            self._closed = True
        return counts

    def _abandon(self) -> None:
        """Close the storage file as it is, writing nothing more (a full disk would refuse it)."""
        self._closed = True
        storage = getattr(self._writer, "storage", None)
        for name in ("bio", "conn"):
            handle = getattr(storage, name, None)
            if handle is not None:
                with contextlib.suppress(Exception):  # the pending buffer cannot be written either
                    handle.close()

    def __enter__(self) -> RawBagWriter:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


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


class _Rows:
    """A float64 matrix filled a row at a time, preallocated for the count the bag's index gives (grown if the
    storage holds more, widened for a longer row), NaN where nothing was put. Each message's values are copied in
    as it is read, so no message (nor the deserialized arrays that are views of its bytes) outlives its row."""

    def __init__(self, n: int, width: int = 0) -> None:
        self.data = np.full((max(n, 1), width), np.nan)

    def put(self, i: int, values: Any) -> None:
        n = len(values)
        if i >= self.data.shape[0] or n > self.data.shape[1]:
            grown = np.full((max(self.data.shape[0], (i + 1) * 2 if i >= self.data.shape[0] else 0),
                             max(self.data.shape[1], n)), np.nan)
            grown[: self.data.shape[0], : self.data.shape[1]] = self.data
            self.data = grown
        self.data[i, :n] = values

    def result(self, n: int, width: int) -> NDArray[np.float64]:
        """The first ``n`` rows, ``width`` columns (a copy unless that is the whole matrix)."""
        if self.data.shape == (n, width):
            return self.data
        return self.data[:n, :width].copy()


class _Times:
    """int64 times filled one at a time (preallocated as :class:`_Rows`)."""

    def __init__(self, n: int) -> None:
        self.data = np.zeros(max(n, 1), np.int64)

    def put(self, i: int, t_ns: int) -> None:
        if i >= self.data.shape[0]:
            self.data = np.concatenate([self.data, np.zeros(i + 1, np.int64)])
        self.data[i] = t_ns

    def result(self, n: int) -> NDArray[np.int64]:
        return self.data[:n].copy() if n < self.data.shape[0] else self.data


class _JointStateAcc:
    def __init__(self, topic: str, count: int, names: Sequence[str] | None = None) -> None:
        self.topic = topic
        self.names: tuple[str, ...] | None = None
        self.n = 0
        self.t_stamp = _Times(count)
        self.t_recv = _Times(count)
        self.count = count
        self.rows: tuple[_Rows, _Rows, _Rows] | None = None
        self.foreign = 0
        self.foreign_names: list[tuple[str, ...]] = []
        if names is not None:
            self._start(tuple(names))

    def _start(self, names: tuple[str, ...]) -> None:
        self.names = names
        self.rows = (_Rows(self.count, len(names)), _Rows(self.count, len(names)), _Rows(self.count, len(names)))

    def add(self, t_ns: int, msg: Any) -> None:
        names = tuple(msg.name)
        if self.names is None:
            self._start(names)
        elif names != self.names:  # another publisher's: left out, counted
            self.foreign += 1
            short = names[:5]
            if len(self.foreign_names) < 3 and short not in self.foreign_names:
                self.foreign_names.append(short)
            return
        assert self.rows is not None
        n = len(names)
        i = self.n
        for rows, field in zip(self.rows, ("position", "velocity", "effort"), strict=True):
            values = getattr(msg, field)
            if len(values) == n:
                rows.put(i, values)
            elif len(values) != 0:
                raise BagError(
                    f"{self.topic}: message {i} has {len(values)} {field} values for {n} joints"
                )
            elif i >= rows.data.shape[0]:
                rows.put(i, ())
        self.t_stamp.put(i, msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec)
        self.t_recv.put(i, t_ns)
        self.n = i + 1

    def result(self) -> JointStateSeries:
        names = self.names or ()
        if self.rows is None:
            mats = [np.full((0, 0), np.nan) for _ in range(3)]
        else:
            mats = [rows.result(self.n, len(names)) for rows in self.rows]
        position, velocity, effort = mats
        return JointStateSeries(self.topic, names, self.t_stamp.result(self.n), self.t_recv.result(self.n), position,
                                velocity, effort, foreign=self.foreign, foreign_names=tuple(self.foreign_names))


class _FloatArrayAcc:
    def __init__(self, topic: str, count: int, fields: Collection[str] | None = None) -> None:
        self.topic = topic
        self.labels: tuple[str, ...] | None = None
        self.sizes: tuple[int, ...] = ()
        self.n = 0
        self.width = 0
        self.t_recv = _Times(count)
        self.rows: _Rows | None = None
        self.count = count
        self.fields = fields
        self.take: NDArray[np.intp] | None = None
        """With ``fields``: the columns kept, in the layout's order."""

    def _select(self, msg: Any) -> None:
        labels = tuple(d.label for d in msg.layout.dim)
        sizes = tuple(int(d.size) for d in msg.layout.dim)
        if self.fields is None:
            self.labels, self.sizes = labels, sizes
            self.rows = _Rows(self.count, len(msg.data))
            return
        keep: list[tuple[str, int]] = []
        cols: list[int] = []
        offset = 0
        for label, size in zip(labels, sizes, strict=False):
            if label in self.fields:
                keep.append((label, size))
                cols.extend(range(offset, offset + size))
            offset += size
        self.labels, self.sizes = tuple(k[0] for k in keep), tuple(k[1] for k in keep)
        self.take = np.asarray(cols, np.intp)
        self.width = len(cols)
        self.rows = _Rows(self.count, len(cols))

    def add(self, t_ns: int, msg: Any) -> None:
        if self.labels is None:
            self._select(msg)
        assert self.rows is not None
        i = self.n
        self.t_recv.put(i, t_ns)
        data = msg.data
        if self.take is None:
            self.rows.put(i, data)
            self.width = max(self.width, len(data))
        elif len(self.take) and len(data) > self.take[-1]:
            self.rows.put(i, np.asarray(data)[self.take])
        else:  # a row shorter than the layout: what it lacks is NaN, as in a whole read
            padded = np.full(int(self.take[-1]) + 1 if len(self.take) else 0, np.nan)
            padded[: len(data)] = data[: len(padded)]
            self.rows.put(i, padded[self.take])
        self.n = i + 1

    def result(self) -> FloatArraySeries:
        data = np.full((0, 0), np.nan) if self.rows is None else self.rows.result(self.n, self.width)
        return FloatArraySeries(self.topic, self.t_recv.result(self.n), data, self.labels or (), self.sizes)


_ACCUMULATORS: Mapping[str, type[_JointStateAcc] | type[_FloatArrayAcc]] = {
    JOINT_STATE: _JointStateAcc,
    FLOAT64_MULTI_ARRAY: _FloatArrayAcc,
}


def read_topics(path: str | Path, topics: Iterable[str], fields: Mapping[str, Collection[str]] | None = None,
                joints: Mapping[str, Sequence[str]] | None = None) -> dict[str, JointStateSeries | FloatArraySeries]:
    """Several topics in one pass over the bag, each as a series by its type.

    Supported types: ``sensor_msgs/msg/JointState`` (-> :class:`JointStateSeries`) and
    ``std_msgs/msg/Float64MultiArray`` (-> :class:`FloatArraySeries`); use :func:`read_messages` for others.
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
        accs: dict[str, _JointStateAcc | _FloatArrayAcc] = {}
        for conn in conns:
            kind = _ACCUMULATORS.get(conn.msgtype)
            if kind is None:
                raise BagError(
                    f"bag {path}: topic {conn.topic} is {conn.msgtype}; arrays are read from "
                    f"{', '.join(_ACCUMULATORS)} (use read_messages for other types)"
                )
            if conn.topic in accs and not isinstance(accs[conn.topic], kind):
                raise BagError(f"bag {path}: topic {conn.topic} carries more than one message type")
            if conn.topic not in accs:
                n = counts.get(conn.topic, 0)
                pick = picks[conn.topic]
                accs[conn.topic] = (_FloatArrayAcc(conn.topic, n, pick) if kind is _FloatArrayAcc
                                    else _JointStateAcc(conn.topic, n, pick if isinstance(pick, tuple) else None))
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
