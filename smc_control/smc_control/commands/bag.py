"""``smc bag repair BAG``: check an MCAP bag's storage files against its ``metadata.yaml``, and repair or refuse.

Reading and writing go through the ``mcap`` package (its ``StreamReader``, ``breakup_chunk`` and ``Writer``); no
MCAP bytes are parsed or built here.

*Whole* means: ``metadata.yaml`` parses as rosbag2 metadata naming the ``.mcap`` files of the folder (one, or
several for a split bag), each file reads record by record up to its footer and closing magic (every chunk
decompresses, zstd, lz4 or none, has its declared size and, where given, its CRC), and the message counts per
topic in the metadata are the counts in the storage. A whole bag is left alone.

Otherwise the bag is repaired, in place:

1. Each storage file is read with ``mcap``'s stream reader (chunks kept whole, CRCs checked) up to the first
   record that is not whole. A recorder stopped by SIGKILL or a full disk leaves such a file (the last one of a
   split bag): no summary, no footer, a cut chunk at the end; the recorder closes a chunk at least every
   ``flush_period_s`` (1 s by default), so at most about that much is lost.
2. A file that is not whole is rewritten: every schema, channel and message read before that point goes into a
   new MCAP file with ``mcap``'s writer (profile ``ros2``, the chunks compressed as the file's were, summary and
   indexes), which then replaces the old one. Where there is no room for the copy (the disk that filled up), the
   file is instead cut after its last whole record and closed with a Data End record, a footer without summary
   and the magic (MCAP allows that; readers then scan the data section).
3. ``metadata.yaml`` (rosbag2 version 9, :func:`smc_control.bag_mcap.metadata_text`) is written from what was
   read: every file with its times and count; per topic the type, serialization format, the offered QoS
   profiles and type hash the channel carries (the hash from the Jazzy typestore where the channel has none),
   the message count; ``custom_data`` keeps the old metadata's entries (when it parsed) and says the bag was
   repaired and what was wrong.

Refused (exit 1, one line): a folder without an ``.mcap`` file (sqlite3 bags keep their committed transactions;
their metadata is not rebuilt here), a file that is not MCAP. ``--dry-run`` reports without writing.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import os
import struct
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.data_stream import RecordBuilder
from mcap.exceptions import InvalidMagic, McapError
from mcap.records import Channel, Chunk, DataEnd, Footer, Header, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import MCAP0_MAGIC, CompressionType, Writer
from ruamel.yaml import YAML

from smc_control.bag_mcap import FileInfo, metadata_text, topic_entry, write_metadata
from smc_msgs_py.errors import SmcError

__all__ = ["McapScan", "RepairError", "RepairReport", "main", "repair_bag", "scan_mcap", "storage_files"]

_UNREADABLE = (McapError, struct.error, ValueError, UnicodeDecodeError, MemoryError, EOFError)
"""What a cut or garbled record raises in the mcap reader."""


class RepairError(SmcError, ValueError):
    """The bag cannot be repaired (no MCAP file, not an MCAP file)."""


@dataclass
class _Channel:
    topic: str
    schema_id: int
    encoding: str
    metadata: dict[str, str]


@dataclass
class McapScan:
    """What the whole records of an MCAP file hold.

    ``good_end`` is the byte offset just after the last whole record of the data section; ``has_footer`` whether
    the file reads to its footer and closing magic. Times are log times (ns, epoch).
    """

    path: Path
    size: int
    good_end: int = 0
    has_footer: bool = False
    chunks: int = 0
    schemas: dict[int, str] = field(default_factory=dict)
    channels: dict[int, _Channel] = field(default_factory=dict)
    counts: dict[int, int] = field(default_factory=dict)
    start_ns: int | None = None
    end_ns: int | None = None
    stop_reason: str = ""
    header_end: int = 0
    """Offset just after the Header record (0: the file has no whole header)."""
    orphans: int = 0
    """Messages on a channel no record defined (not recoverable)."""
    compression: str = ""
    """The first chunk's compression (``zstd``, ``lz4`` or ``''``)."""

    @property
    def messages(self) -> int:
        return sum(self.counts.values())

    def topic_counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for cid, ch in self.channels.items():
            out[ch.topic] = out.get(ch.topic, 0) + self.counts.get(cid, 0)
        return out

    def _take(self, record: McapRecord, sink: Callable[[McapRecord], None] | None) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = record.name
        elif isinstance(record, Channel):
            self.channels[record.id] = _Channel(record.topic, record.schema_id, record.message_encoding,
                                                dict(record.metadata))
            self.counts.setdefault(record.id, 0)
        elif isinstance(record, Message):
            if record.channel_id not in self.channels:
                self.orphans += 1
                return
            self.counts[record.channel_id] += 1
            t = record.log_time
            self.start_ns = t if self.start_ns is None else min(self.start_ns, t)
            self.end_ns = t if self.end_ns is None else max(self.end_ns, t)
        elif not isinstance(record, Metadata):
            return
        if sink is not None:
            sink(record)


def _chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The records of a chunk, checked: it decompresses, has its declared size and CRC (``mcap`` checks both)."""
    if chunk.compression == "" and len(chunk.data) != chunk.uncompressed_size:
        raise ValueError(f"chunk holds {len(chunk.data)} of {chunk.uncompressed_size} bytes")
    return breakup_chunk(chunk, validate_crc=True)


def scan_mcap(path: str | Path, sink: Callable[[McapRecord], None] | None = None) -> McapScan:
    """Read ``path`` with ``mcap``'s stream reader up to the first record that is not whole.

    ``sink`` gets every whole schema, channel, message and metadata record in file order (chunks opened).
    RepairError when the file is not MCAP at all.
    """
    path = Path(path)
    with path.open("rb") as f:
        size = os.fstat(f.fileno()).st_size
        scan = McapScan(path, size)
        if size < len(MCAP0_MAGIC):
            if not MCAP0_MAGIC.startswith(f.read()):
                raise RepairError(f"{path} is not an MCAP file (bad magic)")
            scan.stop_reason = f"file of {size} bytes, no header"
            return scan
        reader = StreamReader(f, emit_chunks=True, validate_crcs=True, record_size_limit=max(size, 1))
        records = iter(reader.records)
        footer = False
        data_end = False
        while True:
            try:
                record = next(records)
                if isinstance(record, Chunk):
                    inner = _chunk_records(record)
            except StopIteration:
                scan.has_footer = footer
                scan.stop_reason = "footer" if footer else "end of file"
                break
            except InvalidMagic as err:
                if scan.header_end == 0 and not footer:
                    raise RepairError(f"{path} is not an MCAP file (bad magic)") from None
                scan.stop_reason = f"no closing magic after the footer ({err})"
                break
            except _UNREADABLE as err:
                what = f"{type(err).__name__}: {err}" if str(err) else type(err).__name__
                scan.stop_reason = f"record after byte {scan.good_end} not whole ({what})"
                break
            if isinstance(record, Header):
                scan.header_end = f.tell()
            elif isinstance(record, Chunk):
                for r in inner:
                    scan._take(r, sink)
                scan.compression = scan.compression or record.compression
                scan.chunks += 1
            elif isinstance(record, DataEnd):
                data_end = True
            elif isinstance(record, Footer):
                footer = True
            else:
                scan._take(record, sink)
            if not (data_end or footer) and scan.header_end:
                scan.good_end = f.tell()
    return scan


def _topic_counts(scans: Sequence[McapScan]) -> dict[str, int]:
    out: dict[str, int] = {}
    for scan in scans:
        for topic, n in scan.topic_counts().items():
            out[topic] = out.get(topic, 0) + n
    return out


@dataclass(frozen=True)
class RepairReport:
    """Outcome of :func:`repair_bag`: ``status`` is ``whole``, ``repaired`` or ``would repair`` (dry run);
    ``scans`` what each storage file holds; ``problems`` what made the bag not whole; ``rewritten`` how the
    storage was made whole (empty: untouched)."""

    bag: Path
    status: str
    scans: tuple[McapScan, ...]
    cut_bytes: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    problems: tuple[str, ...] = ()
    rewritten: str = ""

    def summary(self) -> str:
        if self.status == "whole" or not self.scans:
            n = sum(self.counts.values())
            return f"{self.bag}: whole ({n} messages, storage and metadata.yaml agree), nothing to do"
        starts = [s.start_ns for s in self.scans if s.start_ns is not None]
        ends = [s.end_ns for s in self.scans if s.end_ns is not None]
        span_s = (max(ends) - min(starts)) / 1e9 if starts and ends else 0.0
        files = f" in {len(self.scans)} files" if len(self.scans) > 1 else ""
        lines = [f"{self.bag}: {self.status}: {sum(s.messages for s in self.scans)} messages on {len(self.counts)} "
                 f"topics in {sum(s.chunks for s in self.scans)} chunks{files}, {span_s:.3f} s of log time; cut "
                 f"{self.cut_bytes} bytes ({self.scans[-1].stop_reason})"
                 + (f"; storage {self.rewritten}" if self.rewritten else "")]
        lines += [f"  problem: {p}" for p in self.problems]
        lines += [f"  {t}: {n}" for t, n in sorted(self.counts.items())]
        return "\n".join(lines)


def _yaml() -> YAML:
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    return yaml


def _read_metadata(bag: Path) -> tuple[dict[str, Any] | None, str]:
    """(the ``rosbag2_bagfile_information`` mapping, '') or (None, why it is not usable)."""
    path = bag / "metadata.yaml"
    if not path.exists():
        return None, "no metadata.yaml"
    try:
        data = _yaml().load(path.read_text("utf8"))
    except Exception as err:  # ruamel raises assorted scanner/parser/constructor errors
        return None, f"metadata.yaml does not parse ({type(err).__name__})"
    info = data.get("rosbag2_bagfile_information") if isinstance(data, dict) else None
    if not isinstance(info, dict) or not isinstance(info.get("topics_with_message_count"), list):
        return None, "metadata.yaml is not rosbag2 metadata (no rosbag2_bagfile_information with topics)"
    return info, ""


def _metadata_counts(info: dict[str, Any]) -> dict[str, int] | None:
    out: dict[str, int] = {}
    try:
        for entry in info["topics_with_message_count"]:
            out[str(entry["topic_metadata"]["name"])] = int(entry["message_count"])
    except (KeyError, TypeError, ValueError):
        return None
    return out


def _problems(info: dict[str, Any] | None, why: str, scans: Sequence[McapScan]) -> list[str]:
    problems = [] if info is not None else [why]
    for scan in scans:
        if not scan.has_footer:
            problems.append(f"storage {scan.path.name} not whole: {scan.stop_reason} "
                            f"({scan.size - scan.good_end} bytes after the last whole record)")
    if info is None:
        return problems
    files = info.get("relative_file_paths")
    names = [scan.path.name for scan in scans]
    if files != names:
        problems.append(f"metadata.yaml names storage {files!r}, the folder holds {', '.join(names)}")
    meta = _metadata_counts(info)
    have = _topic_counts(scans)
    if meta is None:
        problems.append("metadata.yaml topic entries are malformed")
    else:
        for topic in sorted(set(meta) | set(have)):
            if meta.get(topic) != have.get(topic):
                problems.append(f"topic {topic}: metadata.yaml says {meta.get(topic, 'nothing')}, storage holds "
                                f"{have.get(topic, 'nothing')} messages")
    total = sum(scan.messages for scan in scans)
    if isinstance(info.get("message_count"), int) and info["message_count"] != total:
        problems.append(f"metadata.yaml says {info['message_count']} messages in all, storage holds {total}")
    return problems


def _metadata(scans: Sequence[McapScan], cut_bytes: int, custom: dict[str, str]) -> str:
    from smc_control.bags import jazzy_typestore

    store = jazzy_typestore()
    yaml = YAML(typ="safe")
    files = [FileInfo(scan.path.name, scan.start_ns or 0, scan.end_ns or 0, scan.messages) for scan in scans]
    topics: dict[str, dict[str, Any]] = {}
    for scan in scans:
        for cid, ch in sorted(scan.channels.items()):
            n = scan.counts.get(cid, 0)
            if ch.topic in topics:
                topics[ch.topic]["message_count"] += n
                continue
            msgtype = scan.schemas.get(ch.schema_id, "")
            qos_text = ch.metadata.get("offered_qos_profiles", "")
            digest = ch.metadata.get("topic_type_hash", "")
            if not digest:
                with contextlib.suppress(KeyError, ValueError):
                    digest = store.hash_rihs01(msgtype)
            topics[ch.topic] = topic_entry(ch.topic, msgtype, (yaml.load(qos_text) if qos_text else None) or [],
                                           digest, n, ch.encoding)
    custom = {**custom, "repaired_by": "smc bag repair", "repair_cut_bytes": str(cut_bytes)}
    return metadata_text(files, list(topics.values()), custom)


class _Copy:
    """Hands the records of a scan to an ``mcap`` writer (ids renumbered by the writer)."""

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.schemas: dict[int, int] = {}
        self.channels: dict[int, int] = {}

    def __call__(self, record: McapRecord) -> None:
        if isinstance(record, Schema):
            self.schemas[record.id] = self.writer.register_schema(record.name, record.encoding, record.data)
        elif isinstance(record, Channel):
            self.channels[record.id] = self.writer.register_channel(
                record.topic, record.message_encoding, self.schemas.get(record.schema_id, 0), dict(record.metadata))
        elif isinstance(record, Message):
            self.writer.add_message(self.channels[record.channel_id], record.log_time, record.data,
                                    record.publish_time, record.sequence)
        elif isinstance(record, Metadata):
            self.writer.add_metadata(record.name, dict(record.metadata))


_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}


def _rewrite(mcap: Path, compression: str) -> McapScan:
    """A new file with every whole record (chunks compressed with ``compression``), written beside ``mcap`` and
    then replacing it; OSError if it fails (the partial copy is removed)."""
    tmp = mcap.with_name(mcap.name + ".repair")
    try:
        with tmp.open("wb") as out:
            writer = Writer(out, compression=_COMPRESSION.get(compression, CompressionType.NONE))
            writer.start(profile="ros2", library="smc bag repair")
            scan = scan_mcap(mcap, _Copy(writer))
            writer.finish()
            out.flush()
            os.fsync(out.fileno())
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
    tmp.replace(mcap)
    return scan


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return bytes(builder.end())


def _close_in_place(mcap: Path, scan: McapScan) -> None:
    """Cut ``mcap`` after its last whole record and close it: Data End, a footer without summary, the magic."""
    with mcap.open("r+b") as f:
        if scan.header_end == 0:  # no whole header: the file starts again
            f.truncate(0)
            f.write(MCAP0_MAGIC + _record_bytes(Header(profile="ros2", library="smc bag repair")))
        else:
            f.truncate(scan.good_end)
            f.seek(scan.good_end)
        f.write(_record_bytes(DataEnd(data_section_crc=0)))
        f.write(_record_bytes(Footer(summary_start=0, summary_offset_start=0, summary_crc=0)))
        f.write(MCAP0_MAGIC)
        f.flush()
        os.fsync(f.fileno())


def _make_whole(scan: McapScan) -> tuple[McapScan, str]:
    """Rewrite the file of ``scan`` whole, or (no room for a copy) cut and close it in place; how it was done."""
    try:
        return _rewrite(scan.path, scan.compression), "rewritten whole (summary and index)"
    except OSError as err:
        if err.errno not in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
            raise
        _close_in_place(scan.path, scan)
        return scan, f"cut and closed in place (no room for a copy: {err.strerror})"


def storage_files(bag: Path) -> list[Path]:
    """The ``.mcap`` files of a bag folder in recording order (``x_0.mcap``, ``x_1.mcap``, ..., ``x_10.mcap``)."""
    def order(path: Path) -> tuple[int, str]:
        stem, _, index = path.stem.rpartition("_")
        return (int(index), stem) if stem and index.isdigit() else (-1, path.stem)

    return sorted(bag.glob("*.mcap"), key=order)


def repair_bag(bag: str | Path, *, dry_run: bool = False) -> RepairReport:
    """Check ``bag`` (a rosbag2 MCAP folder) and repair it when it is not whole; see the module docstring."""
    bag = Path(bag)
    if not bag.is_dir():
        raise RepairError(f"{bag} is not a bag folder")
    files = storage_files(bag)
    if not files:
        others = ", ".join(p.name for p in bag.iterdir()) or "nothing"
        raise RepairError(f"{bag}: no .mcap file (folder holds {others})")
    scans = [scan_mcap(mcap) for mcap in files]
    info, why = _read_metadata(bag)
    problems = _problems(info, why, scans)
    counts = _topic_counts(scans)
    if not problems:
        return RepairReport(bag, "whole", tuple(scans), 0, counts)
    cut = sum(scan.size - scan.good_end for scan in scans if not scan.has_footer)
    if dry_run:
        return RepairReport(bag, "would repair", tuple(scans), cut, counts, tuple(problems))
    done = [_make_whole(scan) if not scan.has_footer else (scan, "") for scan in scans]
    scans = [scan for scan, _ in done]
    rewritten = "; ".join(f"{scan.path.name} {how}" if len(scans) > 1 else how for scan, how in done if how)
    counts = _topic_counts(scans)
    custom = {str(k): str(v) for k, v in ((info or {}).get("custom_data") or {}).items()}
    custom["repair_problems"] = "; ".join(problems)[:2000]
    text = _metadata(scans, cut, custom)
    try:
        write_metadata(bag, text)
    except OSError as err:
        done_text = f"the storage is {rewritten}, but " if rewritten else ""
        raise RepairError(f"{bag}: {done_text}metadata.yaml ({len(text)} bytes) cannot be written "
                          f"({err.strerror}): free some space and run smc bag repair again") from None
    return RepairReport(bag, "repaired", tuple(scans), cut, counts, tuple(problems), rewritten)


def main(argv: Sequence[str] | None = None) -> int:
    """``smc bag repair BAG [--dry-run]``; exit code 0 repaired or whole, 1 refused, 2 bad command line."""
    parser = argparse.ArgumentParser(prog="smc bag", description="bag maintenance")
    sub = parser.add_subparsers(dest="action", required=True)
    rep = sub.add_parser("repair", help="check an MCAP bag against its metadata.yaml; repair it in place if not whole")
    rep.add_argument("bag", type=Path, help="bag folder")
    rep.add_argument("--dry-run", action="store_true", help="check and report, write nothing")
    try:
        args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    except SystemExit as err:
        return 0 if err.code == 0 else 2
    try:
        report = repair_bag(args.bag, dry_run=args.dry_run)
    except (RepairError, OSError) as err:
        print(f"smc bag repair: {err}", file=sys.stderr)
        return 1
    print(report.summary())
    return 0


if __name__ == "__main__":
    sys.exit(main())
