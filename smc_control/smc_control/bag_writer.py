"""Write a rosbag2 bag of already-serialized (CDR) messages, within a byte budget: :class:`RawBagWriter`.

Plain Python with ``rosbags`` (no rclpy): the recorder node hands it the bytes a ``raw=True`` subscription
delivered. Bags are rosbag2 version 9 with the MCAP storage plugin (what Jazzy's ``ros2 bag record`` writes), or
sqlite3; message definitions and RIHS01 type hashes come from the Jazzy typestore of ``rosbags``
(:func:`smc_control.bags.jazzy_typestore`). :meth:`RawBagWriter.flush` reaches into the storage writers of
``rosbags`` through :mod:`smc_control.rosbags_internals`, the one place that does.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType

from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys.store import Typestore

from smc_control import rosbags_internals
from smc_control.bags import (
    MESSAGE_RECORD_BYTES,
    NS_PER_S,
    STRING,
    BagBudgetError,
    BagError,
    BagStorageError,
    jazzy_typestore,
)

__all__ = ["RawBagWriter", "make_qos"]

_STORAGE = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}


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
        dies, not when the machine does. Returns whether anything was flushed (through
        :mod:`smc_control.rosbags_internals`: the public ``rosbags`` writer has no flush).
        """
        storage = rosbags_internals.storage_of(self._writer)
        if not self._open or self._closed or storage is None or self.failure is not None:
            return False
        try:
            flushed = rosbags_internals.flush_mcap(storage)
        except OSError as err:
            raise self._fail(err) from err
        if flushed is not None:
            return flushed
        return rosbags_internals.commit_sqlite3(storage)

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics and their message types."""
        return {name: conn.msgtype for name, conn in self._topics.items()}

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        by_id = rosbags_internals.message_counts(self._writer)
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
        rosbags_internals.close_storage_files(rosbags_internals.storage_of(self._writer))

    def __enter__(self) -> RawBagWriter:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

