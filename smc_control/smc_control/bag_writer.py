"""Write a rosbag2 bag of already-serialized (CDR) messages, within a byte budget: :class:`RawBagWriter`.

Plain Python (no rclpy): the recorder node hands it the bytes a ``raw=True`` subscription delivered. Bags are
rosbag2 version 9 with the MCAP storage plugin, as Jazzy's ``ros2 bag record`` writes them (through the ``mcap``
package, :mod:`smc_control.bag_mcap`: chunks zstd-compressed by default, files split by size or duration on
request, ``ros_distro: jazzy``), or sqlite3 (through ``rosbags``, one file, uncompressed); message definitions and
RIHS01 type hashes come from the Jazzy typestore of ``rosbags`` (:func:`smc_control.bags.jazzy_typestore`).
The sqlite3 writer's flush reaches into ``rosbags`` through :mod:`smc_control.rosbags_internals`, the one place
that does.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from types import TracebackType

from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from smc_control import rosbags_internals
from smc_control.bag_mcap import COMPRESSIONS, ROS_DISTRO, McapBag, write_metadata, yaml_text
from smc_control.bags import (
    MESSAGE_RECORD_BYTES,
    NS_PER_S,
    STRING,
    BagBudgetError,
    BagError,
    BagStorageError,
    jazzy_typestore,
)

__all__ = ["STORAGES", "RawBagWriter", "make_qos"]

STORAGES = ("mcap", "sqlite3")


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


class _Sqlite3Bag:
    """``rosbags``' sqlite3 writer behind :class:`~smc_control.bag_mcap.McapBag`'s methods (one file, no compression;
    its ``metadata.yaml`` names the distribution as the MCAP bags do)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._writer = Writer(path, version=9, storage_plugin=StoragePlugin.SQLITE3)
        self._connections: dict[int, Connection] = {}

    def open(self) -> _Sqlite3Bag:
        self._writer.open()
        return self

    def add_channel(self, topic: str, msgtype: str, qos: Sequence[Qos], typestore: Typestore) -> Connection:
        conn = self._writer.add_connection(topic, msgtype, typestore=typestore, offered_qos_profiles=list(qos))
        self._connections[conn.id] = conn
        return conn

    def write(self, channel_id: int, log_time_ns: int, data: bytes | memoryview) -> None:
        self._writer.write(self._connections[channel_id], log_time_ns, data)

    @property
    def counts(self) -> dict[int, int]:
        return rosbags_internals.message_counts(self._writer)

    def flush(self) -> bool:
        storage = rosbags_internals.storage_of(self._writer)
        return storage is not None and rosbags_internals.commit_sqlite3(storage)

    def close(self) -> None:
        self._writer.close()
        meta = self.path / "metadata.yaml"
        data = YAML(typ="safe").load(meta.read_text("utf8"))
        data["rosbag2_bagfile_information"]["ros_distro"] = ROS_DISTRO
        write_metadata(self.path, yaml_text(data))

    def abandon(self) -> None:
        rosbags_internals.close_storage_files(rosbags_internals.storage_of(self._writer))


class RawBagWriter:
    """Write already-serialized (CDR) messages into a new rosbag2 bag.

    ``path`` is the bag folder; it must not exist yet (rosbag2 never overwrites). Usage::

        with RawBagWriter(path) as bag:
            conn = bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
            bag.write(conn, t_recv_ns, cdr_bytes)

    ``close()`` writes ``metadata.yaml`` with the message counts; a bag whose writer never closed (a recorder
    killed with SIGKILL) has none and :func:`check_bag` says so.

    MCAP storage: ``compression`` is the chunks' (``zstd``, the default, or ``none``); ``max_file_bytes`` and
    ``max_file_duration_s`` split the bag into several storage files, a new one once the current one holds that
    many bytes on disk or spans that long (0: no split; :mod:`smc_control.bag_mcap`). sqlite3 takes neither
    split: a :class:`BagError` says so; its bags are not compressed.

    ``max_bytes`` bounds the whole bag, every file together: :attr:`bytes_written` counts each message's payload
    plus :data:`MESSAGE_RECORD_BYTES` (before compression), and the write that would take it past ``max_bytes``
    is refused with :class:`BagBudgetError` (that one and every later one; the bag stays open for :meth:`close`
    to finish whole). ``on_near_budget`` is called once, by the write that takes :attr:`bytes_written` to
    ``near_fraction`` of ``max_bytes`` or past it.
    """

    def __init__(self, path: str | Path, *, storage: str = "mcap", typestore: Typestore | None = None,
                 max_bytes: int | None = None, near_fraction: float = 0.9,
                 on_near_budget: Callable[[int, int], None] | None = None, compression: str = "zstd",
                 max_file_bytes: int = 0, max_file_duration_s: float = 0.0) -> None:
        if storage not in STORAGES:
            raise BagError(f"storage {storage!r} unknown; accepted: {', '.join(STORAGES)}")
        if compression not in COMPRESSIONS:
            raise BagError(f"chunk compression {compression!r} unknown; accepted: {', '.join(COMPRESSIONS)}")
        if storage != "mcap" and (max_file_bytes or max_file_duration_s):
            raise BagError(f"a {storage} bag is one file: splitting it (by size or duration) needs the mcap storage")
        self.path = Path(path)
        self.typestore = typestore if typestore is not None else jazzy_typestore()
        if self.path.exists():
            raise BagError(f"bag folder {self.path} exists already; rosbag2 bags are never overwritten")
        self.storage = storage
        self._bag: McapBag | _Sqlite3Bag = (
            McapBag(self.path, compression=compression, max_file_bytes=int(max_file_bytes),
                    max_file_duration_ns=round(float(max_file_duration_s) * NS_PER_S))
            if storage == "mcap" else _Sqlite3Bag(self.path))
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
        """Create the bag folder and its (first) storage file."""
        try:
            self._bag.open()
        except Exception as err:  # rosbags raises WriterError, the OS raises OSError
            raise BagError(f"cannot create bag {self.path}: {err}") from err
        self._open = True
        return self

    @property
    def files(self) -> list[str]:
        """The bag's storage files so far (names in its folder)."""
        if isinstance(self._bag, McapBag):
            return [f.path for f in self._bag.files]
        return [f"{self.path.name}.db3"] if self._open else []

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
        conn = self._bag.add_channel(topic, msgtype, list(offered_qos), self.typestore)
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
            self._bag.write(connection.id, timestamp_ns, data)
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

        MCAP: the open chunk is closed and the file buffer handed to the OS; each closed chunk with its message
        index is then whole on disk and :mod:`smc_control.commands.bag` can recover it. sqlite3: the open
        transaction is committed. Not an ``fsync``: this bounds the loss when the process dies, not when the
        machine does. Returns whether anything was flushed.
        """
        if not self._open or self._closed or self.failure is not None:
            return False
        try:
            return self._bag.flush()
        except OSError as err:
            raise self._fail(err) from err

    @property
    def topics(self) -> dict[str, str]:
        """Registered topics and their message types."""
        return {name: conn.msgtype for name, conn in self._topics.items()}

    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        by_id = self._bag.counts
        return {name: by_id[conn.id] for name, conn in self._topics.items()}

    def close(self) -> dict[str, int]:
        """Finish the storage file and write ``metadata.yaml``; returns the counts per topic. Idempotent."""
        counts = self.counts()
        if self._open and not self._closed and self.failure is not None:
            self._abandon()
        elif self._open and not self._closed:
            try:
                self._bag.close()
            except OSError as err:
                self._fail(err)
                self._abandon()
                raise self.failure from err  # type: ignore[misc]
            self._closed = True
        return counts

    def _abandon(self) -> None:
        """Close the storage file as it is, writing nothing more (a full disk would refuse it)."""
        self._closed = True
        self._bag.abandon()

    def __enter__(self) -> RawBagWriter:
        return self.open()

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()

