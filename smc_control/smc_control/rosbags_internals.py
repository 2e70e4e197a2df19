"""The one place that reaches into ``rosbags`` beyond its public API (``rosbags`` 0.11, pinned in requirements.txt).

MCAP bags are written through the ``mcap`` package (:mod:`smc_control.bag_mcap`), which has a public flush;
sqlite3 bags through ``rosbags.rosbag2.Writer``. What the project needs beyond the public API of ``rosbags``:
for sqlite3, to commit the messages written so far while the bag stays open (so that a recorder killed with
SIGKILL loses at most the last flush interval), to close the storage without writing more into it (a full disk
refuses it), and the message counts per connection; for MCAP, the QoS profiles in rosbag2's version 9 form
(what ``rosbags`` writes into ``metadata.yaml``, so that its reader matches a channel to its topic). Each use is
one function here; :data:`PRIVATE_ATTRIBUTES` names every attribute they touch, and tests/test_private_apis.py
checks each on real ``rosbags`` objects, so an upgrade that renames one fails that test by name instead of
making :meth:`~smc_control.bag_writer.RawBagWriter.flush` silently flush nothing.
"""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

from rosbags.interfaces import Qos
from rosbags.rosbag2 import Writer
from rosbags.rosbag2 import metadata as rosbag2_metadata

__all__ = ["PRIVATE_ATTRIBUTES", "close_storage_files", "commit_sqlite3", "message_counts", "qos_profiles",
           "storage_of"]

PRIVATE_ATTRIBUTES: dict[str, tuple[tuple[str, str], ...]] = {
    "Writer": (
        ("storage", "the storage plugin's writer, set by open(), None once closed"),
        ("counts", "messages written per connection id"),
    ),
    "Sqlite3Writer": (("conn", "the sqlite3 connection, whose open transaction holds the messages not committed"),),
    "rosbag2.metadata": (("dump_qos_v9", "QoS profiles as rosbag2 version 9 writes them in metadata.yaml"),),
}
"""Class or module -> (attribute, what it is) of every private attribute used below."""


def storage_of(writer: Writer) -> Any | None:
    """The storage plugin's writer behind ``writer`` (``Writer.storage``), None when not open or closed."""
    return getattr(writer, "storage", None)


def message_counts(writer: Writer) -> dict[int, int]:
    """Messages written per connection id (``Writer.counts``, what ``metadata.yaml`` is written from)."""
    return writer.counts


def commit_sqlite3(storage: Any) -> bool:
    """Commit a sqlite3 storage's open transaction (``Sqlite3Writer.conn``); False: ``storage`` is not sqlite3."""
    conn = getattr(storage, "conn", None)
    if conn is None:
        return False
    conn.commit()
    return True


def close_storage_files(storage: Any) -> None:
    """Close the storage's connection (``Sqlite3Writer.conn``) as it is, writing nothing more."""
    conn = getattr(storage, "conn", None)
    if conn is not None:
        with contextlib.suppress(Exception):
            conn.close()


def qos_profiles(qos: Sequence[Qos]) -> list[dict[str, Any]]:
    """QoS profiles as rosbag2 version 9 writes them (``rosbag2.metadata.dump_qos_v9``): rosbags' reader matches a
    channel's profiles to its topic's in ``metadata.yaml``, so both must be written in its form."""
    return [dict(p) for p in rosbag2_metadata.dump_qos_v9(list(qos))]
