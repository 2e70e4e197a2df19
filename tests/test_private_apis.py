"""The private APIs of libraries the project uses, each checked where it is used: an upgrade that removes or
renames one fails here by name, not as a writer that silently flushes nothing.

``rosbags``: :mod:`smc_control.rosbags_internals` (behind the sqlite3 ``RawBagWriter.flush``, ``close``, ``counts``,
and the QoS profiles the MCAP writer stores).
"""

from __future__ import annotations

import sqlite3
import time
from pathlib import Path
from typing import Any

from mcap.records import Message
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2 import metadata as rosbag2_metadata
from rosbags.rosbag2.metadata import parse_qos

from smc_control import rosbags_internals
from smc_control.bag_writer import RawBagWriter, make_qos
from smc_control.bags import jazzy_typestore
from smc_control.commands.bag import scan_mcap

STRING = "std_msgs/msg/String"


def _payload(text: str) -> bytes:
    ts = jazzy_typestore()
    return bytes(ts.serialize_cdr(ts.types[STRING](data=text), STRING))


def _has_all(owner: str, obj: Any) -> None:
    for name, what in rosbags_internals.PRIVATE_ATTRIBUTES[owner]:
        assert hasattr(obj, name), (
            f"rosbags {owner}.{name} ({what}) is gone: smc_control/rosbags_internals.py uses it for "
            "RawBagWriter.flush/close/counts; adapt that module to this rosbags version")


def test_rosbags_still_has_the_private_attributes_the_raw_writer_uses(tmp_path: Path) -> None:
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.SQLITE3)
    writer.open()
    try:
        conn = writer.add_connection("/t", STRING, typestore=jazzy_typestore())
        writer.write(conn, time.time_ns(), _payload("x"))
        _has_all("Writer", writer)
        backend = rosbags_internals.storage_of(writer)
        assert backend is not None, "rosbags Writer.storage is None after open(): RawBagWriter.flush flushes nothing"
        _has_all("Sqlite3Writer", backend)
        assert rosbags_internals.message_counts(writer) == {conn.id: 1}, "rosbags Writer.counts: not per connection"
    finally:
        writer.close()
    _has_all("rosbag2.metadata", rosbag2_metadata)
    qos = make_qos(reliability=2, durability=2, depth=7)
    (profile,) = rosbags_internals.qos_profiles([qos])
    assert profile["reliability"] == "best_effort" and profile["depth"] == 7
    assert parse_qos([profile]) == [qos], "rosbags' reader does not read back the QoS form the MCAP writer stores"


def test_mcap_flush_puts_the_written_messages_on_disk_while_the_bag_is_open(tmp_path: Path) -> None:
    payload = _payload("flushed-" + "y" * 64)
    bag = RawBagWriter(tmp_path / "bag").open()
    conn = bag.add_topic("/t", STRING)
    bag.write(conn, time.time_ns(), payload)
    (storage_file,) = (tmp_path / "bag").glob("*.mcap")

    def on_disk() -> list[bytes]:
        out: list[bytes] = []
        scan_mcap(storage_file, lambda r: out.append(r.data) if isinstance(r, Message) else None)
        return out

    assert on_disk() == []  # still in the open chunk
    assert bag.flush() is True
    assert on_disk() == [payload], "RawBagWriter.flush left the message out of the MCAP file"
    assert bag.flush() is False  # nothing pending
    assert bag.close() == {"/t": 1}


def test_sqlite3_flush_commits_the_written_messages(tmp_path: Path) -> None:
    bag = RawBagWriter(tmp_path / "bag", storage="sqlite3").open()
    conn = bag.add_topic("/t", STRING)
    for _ in range(3):
        bag.write(conn, time.time_ns(), _payload("z"))
    assert bag.flush() is True
    with sqlite3.connect(tmp_path / "bag" / "bag.db3") as other:
        (n,) = other.execute("SELECT count(*) FROM messages").fetchone()
    assert n == 3, "RawBagWriter.flush did not commit the sqlite3 transaction"
    assert bag.close() == {"/t": 3}
