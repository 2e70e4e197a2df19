"""``smc bag repair BAG``: make the MCAP bag of a killed recorder readable again (no rclpy).

A recorder stopped by SIGKILL leaves a bag folder with an ``.mcap`` file that has no summary, no footer and no
``metadata.yaml``: ``rosbags`` (and ``ros2 bag``) refuse to open it. What is on disk is still good up to the last
whole record: the MCAP data section is a sequence of ``opcode (u8) | length (u64) | content`` records, and the
recorder closes a chunk (a record holding messages, and the schema and channel records of topics added while it
was open) at least every ``flush_period_s`` (1 s by default), so at most about that much is lost.

The repair, in place:

1. Scan the records after the header. A record is *whole* if its length fits in the file and, for a chunk, its
   content decompresses (none, zstd or lz4), has the declared size (and CRC when one is given) and its inner
   records parse. The scan stops at the first record that is not whole; everything from there on is cut off.
   Message index records (0x07) that follow a chunk are kept when whole.
2. Append a Data End record and a Footer with summary offset 0 (MCAP allows a file without a summary section;
   readers then scan the data section, which ``rosbags`` does), then the closing magic.
3. Write ``metadata.yaml`` (rosbag2 version 9) from the scan: per topic the type, serialization format, the
   offered QoS profiles the channel record carries, the message count, and the RIHS01 type hash from the Jazzy
   typestore (empty for a type it does not know); ``custom_data`` says the bag was repaired and how many bytes
   were cut. Start time and duration follow the log times of the recovered messages.

A bag that has its ``metadata.yaml`` is left alone ("whole"). A file that ends in a valid footer but has no
``metadata.yaml`` gets only the ``metadata.yaml``. ``--dry-run`` scans and reports without writing.
Only MCAP storage is handled; a sqlite3 bag of a killed recorder keeps its committed transactions (the recorder
commits every ``flush_period_s``) and needs only a ``metadata.yaml`` (not done here).
"""

from __future__ import annotations

import argparse
import binascii
import os
import struct
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path

from ruamel.yaml import YAML

__all__ = ["McapScan", "RepairError", "RepairReport", "main", "repair_bag", "scan_mcap"]

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_MESSAGE_INDEX, OP_DATA_END = (
    0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07, 0x0F,
)
_RECORD_HEAD = struct.Struct("<BQ")


class RepairError(ValueError):
    """The bag cannot be repaired (no MCAP file, not an MCAP file, several storage files)."""


class _TruncatedError(Exception):
    """A record's content ends before its declared length (internal)."""


@dataclass
class _Channel:
    topic: str
    schema_id: int
    encoding: str
    metadata: dict[str, str]


@dataclass
class McapScan:
    """What the whole records of an MCAP file hold.

    ``good_end`` is the byte offset just after the last whole record of the data section (the file is cut
    there); ``has_footer`` whether the file already ends in a valid footer. Times are log times (ns, epoch).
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
    """Offset just after the Header record (0: the file has no whole header; the repair writes one)."""

    @property
    def messages(self) -> int:
        return sum(self.counts.values())


def _string(buf: memoryview, off: int) -> tuple[str, int]:
    if off + 4 > len(buf):
        raise _TruncatedError
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    if off + n > len(buf):
        raise _TruncatedError
    return bytes(buf[off : off + n]).decode("utf-8"), off + n


def _string_map(buf: memoryview, off: int) -> tuple[dict[str, str], int]:
    if off + 4 > len(buf):
        raise _TruncatedError
    (n,) = struct.unpack_from("<I", buf, off)
    off += 4
    end = off + n
    if end > len(buf):
        raise _TruncatedError
    out: dict[str, str] = {}
    while off < end:
        key, off = _string(buf, off)
        out[key], off = _string(buf, off)
    return out, end


def _decompress(data: bytes, compression: str) -> bytes:
    if compression == "":
        return data
    if compression == "zstd":
        if sys.version_info >= (3, 14):
            from compression import zstd
        else:
            from backports import zstd
        return bytes(zstd.decompress(data))
    if compression == "lz4":
        from lz4.frame import decompress as lz4_decompress  # type: ignore[import-untyped]

        return bytes(lz4_decompress(data))
    raise _TruncatedError  # an unknown compression: the chunk cannot be used


def _inner_records(scan: McapScan, buf: memoryview) -> None:
    """Schemas, channels and messages of a data section or a chunk's content (all of ``buf``)."""
    off = 0
    while off < len(buf):
        if off + 9 > len(buf):
            raise _TruncatedError
        op, length = _RECORD_HEAD.unpack_from(buf, off)
        off += 9
        if off + length > len(buf):
            raise _TruncatedError
        _record(scan, op, buf[off : off + length])
        off += length


def _record(scan: McapScan, op: int, rec: memoryview) -> None:
    if op == OP_SCHEMA:
        if len(rec) < 2:
            raise _TruncatedError
        (sid,) = struct.unpack_from("<H", rec, 0)
        scan.schemas[sid], _ = _string(rec, 2)
    elif op == OP_CHANNEL:
        if len(rec) < 4:
            raise _TruncatedError
        cid, sid = struct.unpack_from("<HH", rec, 0)
        topic, off = _string(rec, 4)
        encoding, off = _string(rec, off)
        metadata, _ = _string_map(rec, off)
        scan.channels[cid] = _Channel(topic, sid, encoding, metadata)
        scan.counts.setdefault(cid, 0)
    elif op == OP_MESSAGE:
        if len(rec) < 22:
            raise _TruncatedError
        cid, _seq, log_time = struct.unpack_from("<HIQ", rec, 0)
        scan.counts[cid] = scan.counts.get(cid, 0) + 1
        scan.start_ns = log_time if scan.start_ns is None else min(scan.start_ns, log_time)
        scan.end_ns = log_time if scan.end_ns is None else max(scan.end_ns, log_time)


def _chunk(rec: memoryview) -> bytes:
    """The uncompressed records of a chunk record, checked against its declared size and CRC."""
    if len(rec) < 28:
        raise _TruncatedError
    _t0, _t1, size, crc = struct.unpack_from("<QQQI", rec, 0)
    compression, off = _string(rec, 28)
    if off + 8 > len(rec):
        raise _TruncatedError
    (n,) = struct.unpack_from("<Q", rec, off)
    off += 8
    if off + n > len(rec):
        raise _TruncatedError
    data = _decompress(bytes(rec[off : off + n]), compression)
    if len(data) != size or (crc and binascii.crc32(data) != crc):
        raise _TruncatedError
    return data


def scan_mcap(path: str | Path) -> McapScan:
    """Scan ``path`` record by record up to the first record that is not whole (see the module docstring)."""
    path = Path(path)
    data = path.read_bytes()
    scan = McapScan(path, len(data))
    buf = memoryview(data)
    if not (data[:8] == MAGIC or MAGIC.startswith(data)):
        raise RepairError(f"{path} is not an MCAP file (bad magic)")
    if len(data) < 8:  # killed before the magic was written: nothing to recover
        scan.stop_reason = f"file of {len(data)} bytes, no header"
        return scan
    off = 8
    while True:
        if off + 9 > len(buf):
            scan.stop_reason = "end of file" if off == len(buf) else f"record head cut at byte {off}"
            break
        op, length = _RECORD_HEAD.unpack_from(buf, off)
        body = off + 9
        if body + length > len(buf):
            scan.stop_reason = f"record 0x{op:02x} at byte {off} cut ({len(buf) - body} of {length} bytes)"
            break
        rec = buf[body : body + length]
        if op == OP_FOOTER:
            scan.has_footer = body + length + 8 == len(buf) and data[-8:] == MAGIC
            scan.stop_reason = "footer" if scan.has_footer else f"footer at byte {off} not at the end"
            break
        if op == OP_DATA_END:
            scan.good_end = body + length
            off = body + length
            continue
        try:
            if op == OP_CHUNK:
                probe = McapScan(path, 0, schemas=dict(scan.schemas), channels=dict(scan.channels),
                                 counts=dict(scan.counts), start_ns=scan.start_ns, end_ns=scan.end_ns)
                _inner_records(probe, memoryview(_chunk(rec)))
                scan.schemas, scan.channels, scan.counts = probe.schemas, probe.channels, probe.counts
                scan.start_ns, scan.end_ns = probe.start_ns, probe.end_ns
                scan.chunks += 1
            elif op == OP_HEADER:
                _string(rec, 0)
                scan.header_end = body + length
            else:
                _record(scan, op, rec)
        except (_TruncatedError, UnicodeDecodeError, ValueError, RuntimeError) as err:
            scan.stop_reason = f"record 0x{op:02x} at byte {off} unreadable ({type(err).__name__})"
            break
        off = body + length
        scan.good_end = off
    return scan


@dataclass(frozen=True)
class RepairReport:
    """Outcome of :func:`repair_bag`: ``status`` is ``whole``, ``repaired`` or ``would repair`` (dry run)."""

    bag: Path
    status: str
    scan: McapScan | None
    cut_bytes: int = 0
    counts: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        if self.scan is None:
            return f"{self.bag}: whole (metadata.yaml present), nothing to do"
        scan = self.scan
        span_s = 0.0 if scan.start_ns is None or scan.end_ns is None else (scan.end_ns - scan.start_ns) / 1e9
        lines = [f"{self.bag}: {self.status}: {scan.messages} messages on {len(self.counts)} topics in "
                 f"{scan.chunks} chunks, {span_s:.3f} s of log time; cut {self.cut_bytes} bytes "
                 f"({scan.stop_reason})"]
        lines += [f"  {t}: {n}" for t, n in sorted(self.counts.items())]
        return "\n".join(lines)


def _metadata(scan: McapScan, mcap: Path, cut_bytes: int) -> dict[str, object]:
    from smc_control.bags import jazzy_typestore

    store = jazzy_typestore()
    yaml = YAML(typ="safe")
    start = scan.start_ns if scan.start_ns is not None else 0
    duration = 0 if scan.end_ns is None else scan.end_ns - start
    topics = []
    for cid, ch in sorted(scan.channels.items()):
        msgtype = scan.schemas.get(ch.schema_id, "")
        qos_text = ch.metadata.get("offered_qos_profiles", "")
        qos = yaml.load(qos_text) if qos_text else []
        try:
            digest = store.hash_rihs01(msgtype)
        except (KeyError, ValueError):
            digest = ""
        topics.append({
            "topic_metadata": {"name": ch.topic, "type": msgtype, "serialization_format": ch.encoding,
                               "offered_qos_profiles": qos if qos is not None else [],
                               "type_description_hash": digest},
            "message_count": scan.counts.get(cid, 0),
        })
    info = {
        "version": 9,
        "storage_identifier": "mcap",
        "relative_file_paths": [mcap.name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": scan.messages,
        "topics_with_message_count": topics,
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": mcap.name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": scan.messages}],
        "custom_data": {"repaired_by": "smc bag repair", "repair_cut_bytes": str(cut_bytes)},
        "ros_distro": "rosbags",
    }
    return {"rosbag2_bagfile_information": info}


def _close_file(path: Path, good_end: int) -> None:
    """Cut ``path`` at ``good_end`` and append Data End, a Footer without summary, and the magic."""
    with path.open("r+b") as f:
        f.truncate(good_end)
        f.seek(good_end)
        if good_end == 0:  # no whole header: start the file again (profile ros2, as rosbags writes it)
            profile, library = b"ros2", b"smc bag repair"
            header = struct.pack("<I", len(profile)) + profile + struct.pack("<I", len(library)) + library
            f.write(MAGIC + _RECORD_HEAD.pack(OP_HEADER, len(header)) + header)
        f.write(_RECORD_HEAD.pack(OP_DATA_END, 4) + struct.pack("<I", 0))
        f.write(_RECORD_HEAD.pack(OP_FOOTER, 20) + struct.pack("<QQI", 0, 0, 0))
        f.write(MAGIC)
        f.flush()
        os.fsync(f.fileno())


def repair_bag(bag: str | Path, *, dry_run: bool = False) -> RepairReport:
    """Make ``bag`` (a rosbag2 MCAP folder left by a killed writer) readable; see the module docstring."""
    bag = Path(bag)
    if not bag.is_dir():
        raise RepairError(f"{bag} is not a bag folder")
    if (bag / "metadata.yaml").exists():
        return RepairReport(bag, "whole", None)
    files = sorted(bag.glob("*.mcap"))
    if len(files) != 1:
        others = ", ".join(p.name for p in bag.iterdir()) or "nothing"
        raise RepairError(f"{bag}: expected one .mcap file, found {len(files)} (folder holds {others})")
    mcap = files[0]
    scan = scan_mcap(mcap)
    cut = 0 if scan.has_footer else scan.size - scan.good_end
    counts: dict[str, int] = {}
    for cid, ch in scan.channels.items():
        counts[ch.topic] = counts.get(ch.topic, 0) + scan.counts.get(cid, 0)
    if dry_run:
        return RepairReport(bag, "would repair", scan, cut, counts)
    if not scan.has_footer:
        _close_file(mcap, scan.good_end if scan.header_end else 0)
    yaml = YAML(typ="safe")
    yaml.default_flow_style = False
    text = StringIO()
    yaml.dump(_metadata(scan, mcap, cut), text)
    tmp = bag / "metadata.yaml.tmp"
    tmp.write_text(text.getvalue(), "utf8")
    tmp.replace(bag / "metadata.yaml")
    return RepairReport(bag, "repaired", scan, cut, counts)


def main(argv: Sequence[str] | None = None) -> int:
    """``smc bag repair BAG [--dry-run]``; exit code 0 repaired or whole, 1 not repairable, 2 bad command line."""
    parser = argparse.ArgumentParser(prog="smc bag", description="bag maintenance")
    sub = parser.add_subparsers(dest="action", required=True)
    rep = sub.add_parser("repair", help="make the MCAP bag of a killed recorder readable (in place)")
    rep.add_argument("bag", type=Path, help="bag folder")
    rep.add_argument("--dry-run", action="store_true", help="scan and report, write nothing")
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
