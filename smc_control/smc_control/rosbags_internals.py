"""The one place that reaches into ``rosbags`` beyond its public API (``rosbags`` 0.11, pinned in requirements.txt).

:class:`smc_control.bag_writer.RawBagWriter` needs what the public ``rosbags.rosbag2.Writer`` does not offer: to put
the messages written so far into the storage file while the bag stays open (so that a recorder killed with
SIGKILL loses at most the last flush interval, and ``smc bag repair`` recovers the rest), to close a storage file
without writing more into it (a full disk refuses the summary), and the message counts per connection. Each use is
one function here; :data:`PRIVATE_ATTRIBUTES` names every attribute they touch, and tests/test_private_apis.py
checks each on real ``rosbags`` writers, so an upgrade that renames one fails that test by name instead of
making :meth:`~smc_control.bag_writer.RawBagWriter.flush` silently flush nothing.
"""

from __future__ import annotations

import contextlib
from typing import Any

from rosbags.rosbag2 import Writer

__all__ = ["PRIVATE_ATTRIBUTES", "close_storage_files", "commit_sqlite3", "flush_mcap", "message_counts",
           "storage_of"]

PRIVATE_ATTRIBUTES: dict[str, tuple[tuple[str, str], ...]] = {
    "Writer": (
        ("storage", "the storage plugin's writer, set by open(), None once closed"),
        ("counts", "messages written per connection id"),
    ),
    "McapWriter": (
        ("chunk", "the pending chunk: the messages written since the last chunk was closed"),
        ("close_chunk", "writes the pending chunk and its message index to the file, starts a new one"),
        ("bio", "the open storage file"),
    ),
    "PendingChunk": (("msgs", "the pending chunk's message index by channel: empty when it holds no message"),),
    "Sqlite3Writer": (("conn", "the sqlite3 connection, whose open transaction holds the messages not committed"),),
}
"""Class -> (attribute, what it is) of every private attribute used below."""


def storage_of(writer: Writer) -> Any | None:
    """The storage plugin's writer behind ``writer`` (``Writer.storage``), None when not open or closed."""
    return getattr(writer, "storage", None)


def message_counts(writer: Writer) -> dict[int, int]:
    """Messages written per connection id (``Writer.counts``, what ``metadata.yaml`` is written from)."""
    return writer.counts


def flush_mcap(storage: Any) -> bool | None:
    """Close an MCAP storage's pending chunk (``McapWriter.chunk``, ``PendingChunk.msgs``,
    ``McapWriter.close_chunk``) and hand the file buffer to the OS (``McapWriter.bio``); each closed chunk with its
    message index is then whole on disk. None: ``storage`` is not MCAP; False: the chunk held no message.
    ``OSError`` from the file passes through."""
    chunk = getattr(storage, "chunk", None)
    if chunk is None:
        return None
    if not chunk.msgs:
        return False
    storage.close_chunk()
    storage.bio.flush()
    return True


def commit_sqlite3(storage: Any) -> bool:
    """Commit a sqlite3 storage's open transaction (``Sqlite3Writer.conn``); False: ``storage`` is not sqlite3."""
    conn = getattr(storage, "conn", None)
    if conn is None:
        return False
    conn.commit()
    return True


def close_storage_files(storage: Any) -> None:
    """Close the storage's file (``McapWriter.bio``) or connection (``Sqlite3Writer.conn``) as it is, writing
    nothing more; what cannot be written (the pending buffer on a full disk) is dropped."""
    for name in ("bio", "conn"):
        handle = getattr(storage, name, None)
        if handle is not None:
            with contextlib.suppress(Exception):
                handle.close()
