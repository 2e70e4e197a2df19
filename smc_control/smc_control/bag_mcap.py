"""rosbag2's MCAP storage as Jazzy's ``ros2 bag record`` writes it, through the ``mcap`` package: :class:`McapBag`
(the storage files of one bag folder, split by size or duration, chunks compressed) and ``metadata.yaml``
(:func:`metadata_text`, which ``smc bag repair`` writes too).

What a bag holds, as rosbag2's MCAP storage plugin (``rosbag2_storage_mcap``, Jazzy) writes it:

- files ``<folder name>_<i>.mcap``, i = 0, 1, ...; a new one is started once the current one holds
  ``max_file_bytes`` on disk or spans ``max_file_duration_ns`` of log time (``ros2 bag record --max-bag-size`` and
  ``--max-bag-duration``; 0: never). Like rosbag2's, the size is what the file holds on disk, so a file passes it
  by at most one chunk. Each file is a whole MCAP file with every schema and channel known when it starts;
- profile ``ros2``; a metadata record ``rosbag2`` holding ``ROS_DISTRO`` (``jazzy``), written when the file is
  opened; a schema per message type (``ros2msg``: the definition with its dependencies); a channel per topic
  (``cdr``) whose metadata holds ``offered_qos_profiles`` (YAML) and ``topic_type_hash`` (RIHS01), the two
  entries rosbag2 reads back; messages with the receive time as log and publish time, sequence 0;
- chunks of at most :data:`CHUNK_BYTES` before compression, zstd-compressed unless ``compression="none"``
  (rosbag2 offers the same through its storage presets ``zstd_fast``/``zstd_small``), with their CRC, message
  indexes, and the summary (statistics, chunk and metadata indexes) at the close;
- ``metadata.yaml`` (rosbag2 version 9) written at the close: every file in ``relative_file_paths`` and
  ``files`` (start, duration, message count each), the topics with their QoS, type hash and counts,
  ``ros_distro: jazzy``. Chunk compression is inside the storage, so ``compression_format``/``compression_mode``
  stay empty, as rosbag2 writes them for it.
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Mapping, Sequence
from io import StringIO
from pathlib import Path
from typing import IO, Any

from mcap.writer import CompressionType, Writer
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinition, MessageDefinitionFormat, Qos
from rosbags.typesys.store import Typestore
from ruamel.yaml import YAML

from smc_control import rosbags_internals
from smc_control.bag_records import schema_text

__all__ = ["CHUNK_BYTES", "COMPRESSIONS", "ROS_DISTRO", "FileInfo", "McapBag", "metadata_text", "topic_entry",
           "write_metadata", "yaml_text"]

ROS_DISTRO = "jazzy"
"""The distribution the bags name (their message definitions are Jazzy's)."""
CHUNK_BYTES = 1024 * 1024
"""A chunk is closed once it holds this much (before compression), or at a flush."""
COMPRESSIONS = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
"""Chunk compressions by the name the recorder's ``chunk_compression`` parameter takes."""
LIBRARY = "smc_control recorder (mcap-python)"
NEVER = 1 << 62


def yaml_text(data: Any) -> str:
    """``data`` as block-style YAML (what rosbag2 writes)."""
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    out = StringIO()
    yaml.dump(data, out)
    return out.getvalue()


@dataclasses.dataclass
class FileInfo:
    """One storage file of a bag: its name in the folder, first and last log time (ns, epoch) and message count."""

    path: str
    start_ns: int = NEVER
    end_ns: int = 0
    count: int = 0

    def entry(self) -> dict[str, Any]:
        """The file's entry in ``metadata.yaml``'s ``files``."""
        start = self.start_ns if self.count else 0
        return {"path": self.path, "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": max(self.end_ns - start, 0) if self.count else 0},
                "message_count": self.count}


def topic_entry(name: str, msgtype: str, qos: Sequence[Mapping[str, Any]], type_hash: str, count: int,
                serialization_format: str = "cdr") -> dict[str, Any]:
    """A topic's entry in ``metadata.yaml``'s ``topics_with_message_count`` (``qos``: version 9 profiles)."""
    return {"topic_metadata": {"name": name, "type": msgtype, "serialization_format": serialization_format,
                               "offered_qos_profiles": [dict(q) for q in qos], "type_description_hash": type_hash},
            "message_count": int(count)}


def metadata_text(files: Sequence[FileInfo], topics: Sequence[Mapping[str, Any]],
                  custom: Mapping[str, str] | None = None) -> str:
    """``metadata.yaml`` of an MCAP bag (rosbag2 version 9) holding ``files`` and ``topics`` (:func:`topic_entry`)."""
    held = [f for f in files if f.count]
    start = min((f.start_ns for f in held), default=0)
    end = max((f.end_ns for f in held), default=start)
    info = {
        "version": 9,
        "storage_identifier": "mcap",
        "relative_file_paths": [f.path for f in files],
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.count for f in files),
        "topics_with_message_count": list(topics),
        "compression_format": "",
        "compression_mode": "",
        "files": [f.entry() for f in files],
        "custom_data": dict(custom) if custom else None,
        "ros_distro": ROS_DISTRO,
    }
    return yaml_text({"rosbag2_bagfile_information": info})


def write_metadata(folder: Path, text: str) -> None:
    """Write ``folder/metadata.yaml`` whole or not at all (a temporary file renamed over it)."""
    tmp = folder / "metadata.yaml.tmp"
    try:
        tmp.write_text(text, "utf8")
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    tmp.replace(folder / "metadata.yaml")


@dataclasses.dataclass
class _Channel:
    topic: str
    msgtype: str
    qos: list[dict[str, Any]]
    type_hash: str
    metadata: dict[str, str]


class McapBag:
    """The MCAP storage files of one new bag folder, written one after the other (see the module docstring).

    ``OSError`` from the file system passes through every method; after one the bag should be :meth:`abandon`-ed.
    """

    def __init__(self, folder: Path, *, compression: str = "zstd", max_file_bytes: int = 0,
                 max_file_duration_ns: int = 0) -> None:
        self.folder = folder
        self._compression = COMPRESSIONS[compression]
        self._max_bytes = int(max_file_bytes) or NEVER
        self._max_ns = int(max_file_duration_ns) or NEVER
        self._splits = self._max_bytes < NEVER or self._max_ns < NEVER
        self.files: list[FileInfo] = []
        """The storage files so far, the last one open."""
        self.counts: dict[int, int] = {}
        """Messages written per channel id (the same ids in every file)."""
        self._schemas: dict[str, tuple[str, str]] = {}
        self._channels: list[_Channel] = []
        self._schema_ids: dict[str, int] = {}
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._unflushed = 0

    def open(self) -> McapBag:
        """Create the folder (it must not exist) and the first storage file."""
        self.folder.mkdir(mode=0o755, parents=True)
        self._start_file()
        return self

    def _start_file(self) -> None:
        name = f"{self.folder.name}_{len(self.files)}.mcap"
        self._stream = (self.folder / name).open("xb")
        self._writer = Writer(self._stream, chunk_size=CHUNK_BYTES, compression=self._compression)
        self._writer.start(profile="ros2", library=LIBRARY)
        self._writer.add_metadata("rosbag2", {"ROS_DISTRO": ROS_DISTRO})
        self.files.append(FileInfo(name))
        self._schema_ids = {}
        for channel in self._channels:
            self._register(channel)

    def _register(self, channel: _Channel) -> int:
        assert self._writer is not None
        schema = self._schema_ids.get(channel.msgtype)
        if schema is None:
            encoding, text = self._schemas[channel.msgtype]
            schema = self._writer.register_schema(channel.msgtype, encoding, text.encode())
            self._schema_ids[channel.msgtype] = schema
        return self._writer.register_channel(channel.topic, "cdr", schema, channel.metadata)

    def add_channel(self, topic: str, msgtype: str, qos: Sequence[Qos], typestore: Typestore) -> Connection:
        """Register a topic of a type ``typestore`` defines, its publishers' ``qos``; returns the connection to
        pass to :meth:`write`."""
        if msgtype not in self._schemas:
            self._schemas[msgtype] = ("ros2msg", schema_text(typestore, msgtype))
        type_hash = typestore.hash_rihs01(msgtype)
        profiles = rosbags_internals.qos_profiles(qos)
        channel = _Channel(topic, msgtype, profiles, type_hash,
                           {"offered_qos_profiles": yaml_text(profiles).strip(), "topic_type_hash": type_hash})
        self._channels.append(channel)
        cid = self._register(channel)
        self.counts[cid] = 0
        msgdef = MessageDefinition(MessageDefinitionFormat.MSG, self._schemas[msgtype][1])
        return Connection(cid, topic, msgtype, msgdef, type_hash, 0, ConnectionExtRosbag2("cdr", list(qos)), None)

    def write(self, channel_id: int, log_time_ns: int, data: bytes | memoryview) -> None:
        """Append one serialized message, in a new file first when the current one is full (size or span)."""
        info = self.files[-1]
        if self._splits and info.count and (log_time_ns - info.start_ns >= self._max_ns
                                            or self._stream.tell() >= self._max_bytes):  # type: ignore[union-attr]
            self._finish_file()
            self._start_file()
            info = self.files[-1]
        self._writer.add_message(channel_id, log_time_ns, data, log_time_ns)  # type: ignore[union-attr, arg-type]
        self.counts[channel_id] += 1
        info.count += 1
        info.start_ns = min(info.start_ns, log_time_ns)
        info.end_ns = max(info.end_ns, log_time_ns)
        self._unflushed += 1

    def flush(self) -> bool:
        """Close the open chunk and hand the file buffer to the OS; False when no message came since the last."""
        if self._writer is None or not self._unflushed:
            return False
        self._writer.flush()
        self._unflushed = 0
        return True

    def _finish_file(self) -> None:
        if self._writer is not None and self._stream is not None:
            self._writer.finish()
            self._stream.close()
            self._writer = self._stream = None

    def close(self, custom: Mapping[str, str] | None = None) -> None:
        """Finish the open file (summary, footer) and write ``metadata.yaml``."""
        self._finish_file()
        topics = [topic_entry(c.topic, c.msgtype, c.qos, c.type_hash, self.counts[cid])
                  for cid, c in enumerate(self._channels, start=1)]
        write_metadata(self.folder, metadata_text(self.files, topics, custom))

    def abandon(self) -> None:
        """Close the open file as it is, writing nothing more (what cannot be written is dropped)."""
        stream, self._writer, self._stream = self._stream, None, None
        if stream is not None:
            with contextlib.suppress(Exception):
                stream.close()
