"""Read what a crash left and rewrite it as a valid, indexed MCAP file.

:func:`scan` reads an MCAP file record by record without trusting its end: it stops cleanly at a
truncated record (the tail a SIGKILL or power cut leaves), decompresses each chunk and checks its
CRC (a bad chunk is counted and skipped, the scan goes on), and yields schemas, channels, messages
and metadata in file order. :func:`recover` writes them to a new file with
:class:`~pickbus.mcap.writer.McapWriter` (same compression, new summary and indexes), adds the
``sequence_gaps`` record computed from the messages' sequence numbers if the source has none (the
recorder writes it at close, which a killed recorder never reached) and a ``recovery`` record.

Inputs: an open binary file (:func:`scan`) or a source path and a new destination path
(:func:`recover`). Outputs: the records and a :class:`ScanReport`; the new file and the number of
messages recovered per topic.
"""

from __future__ import annotations

import io
import json
import os
import zlib
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import BinaryIO, Iterator, Union

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Message, Metadata, Schema

from pickbus.mcap.channels import is_derived
from pickbus.mcap.seq_stats import SeqStats, gaps_record
from pickbus.mcap.writer import MAGIC, McapWriter

__all__ = ["scan", "recover", "ScanReport", "Record"]

Record = Union[Schema, Channel, Message, Metadata]


@dataclass
class ScanReport:
    """What :func:`scan` found."""

    size: int = 0
    good_bytes: int = 0          # offset just past the last complete record
    records: int = 0
    chunks_ok: int = 0
    chunks_bad: int = 0
    messages: int = 0
    truncated: bool = False      # the file ends inside a record
    has_footer: bool = False
    compression: str = ""
    errors: list[str] = field(default_factory=list)

    @property
    def truncated_bytes(self) -> int:
        return self.size - self.good_bytes


def _chunk_records(chunk: Chunk) -> list[Record]:
    if chunk.compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk decompressed to {len(data)} bytes, expected {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    out: list[Record] = []
    s = ReadDataStream(io.BytesIO(data))
    n = len(data)
    while s.count < n:
        opcode = s.read1()
        length = s.read8()
        if s.count + length > n:
            raise ValueError("record runs past the end of its chunk")
        if opcode == Opcode.MESSAGE:
            out.append(Message.read(s, length))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(s))
        elif opcode == Opcode.SCHEMA:
            out.append(Schema.read(s))
        else:
            s.read(length)
    return out


def scan(f: BinaryIO, report: ScanReport | None = None) -> Iterator[Record]:
    """Yield the schemas, channels, messages and metadata of a possibly truncated MCAP stream."""
    rep = report if report is not None else ScanReport()
    f.seek(0, os.SEEK_END)
    rep.size = f.tell()
    f.seek(0)
    if f.read(len(MAGIC)) != MAGIC:
        raise ValueError("not an MCAP file (bad magic)")
    pos = len(MAGIC)
    rep.good_bytes = pos
    while True:
        head = f.read(9)
        if len(head) == 0:
            break
        if len(head) < 9:
            rep.truncated = True
            break
        opcode = head[0]
        length = int.from_bytes(head[1:9], "little")
        if pos + 9 + length > rep.size:
            rep.truncated = True
            break
        body = f.read(length)
        pos += 9 + length
        rep.good_bytes = pos
        rep.records += 1
        s = ReadDataStream(io.BytesIO(body))
        try:
            if opcode == Opcode.SCHEMA:
                yield Schema.read(s)
            elif opcode == Opcode.CHANNEL:
                yield Channel.read(s)
            elif opcode == Opcode.MESSAGE:
                rep.messages += 1
                yield Message.read(s, length)
            elif opcode == Opcode.METADATA:
                yield Metadata.read(s)
            elif opcode == Opcode.CHUNK:
                chunk = Chunk.read(s)
                rep.compression = rep.compression or chunk.compression
                try:
                    recs = _chunk_records(chunk)
                except Exception as exc:
                    rep.chunks_bad += 1
                    rep.errors.append(f"chunk at byte {pos - 9 - length}: {exc}")
                    continue
                rep.chunks_ok += 1
                for r in recs:
                    if isinstance(r, Message):
                        rep.messages += 1
                    yield r
            elif opcode == Opcode.DATA_END:
                # the summary section follows; everything in it repeats what we have read
                rep.has_footer = True
                break
            elif opcode == Opcode.FOOTER:
                rep.has_footer = True
                break
        except Exception as exc:
            rep.errors.append(f"record (opcode {opcode:#x}) at byte {pos - 9 - length}: {exc}")


def recover(src: str | Path, dst: str | Path) -> tuple[ScanReport, dict[str, int]]:
    """Rewrite ``src`` (possibly truncated) as an indexed MCAP file ``dst`` (must not exist).

    Returns the scan report and the number of recovered messages per topic.
    """
    src, dst = Path(src), Path(dst)
    rep = ScanReport()
    counts: dict[str, int] = {}
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    topics: dict[int, str] = {}
    seq: dict[int, SeqStats] = {}
    derived: set[int] = set()
    had_gaps = False
    with open(src, "rb") as f:
        # peek at the compression so the copy keeps it
        probe = ScanReport()
        for r in scan(f, probe):
            if probe.compression:
                break
        compression = probe.compression or "zstd"
        with McapWriter(dst, compression=compression if compression in ("zstd", "lz4") else "none",
                        chunk_interval_s=1e9) as w:
            for r in scan(f, rep):
                if isinstance(r, Schema):
                    if r.id not in schema_map:
                        schema_map[r.id] = w.register_schema(r.name, r.data, r.encoding) if r.id else 0
                elif isinstance(r, Channel):
                    if r.id not in channel_map:
                        channel_map[r.id] = w.register_channel(r.topic, r.message_encoding,
                                                               schema_map.get(r.schema_id, 0), r.metadata)
                        topics[r.id] = r.topic
                        if is_derived(r.metadata):
                            derived.add(r.id)
                elif isinstance(r, Message):
                    cid = channel_map.get(r.channel_id)
                    if cid is None:
                        rep.errors.append(f"message on unknown channel {r.channel_id} skipped")
                        continue
                    w.add_message(cid, r.log_time, r.publish_time, r.sequence, r.data)
                    t = topics[r.channel_id]
                    counts[t] = counts.get(t, 0) + 1
                    if r.channel_id not in derived:
                        st = seq.get(r.channel_id)
                        if st is None:
                            st = seq[r.channel_id] = SeqStats()
                        st.update(r.sequence)
                elif isinstance(r, Metadata):
                    had_gaps = had_gaps or r.name == "sequence_gaps"
                    w.add_metadata(r.name, r.metadata)
            if not had_gaps:
                gaps = gaps_record((topics[c], s) for c, s in seq.items() if s.first_seq)
                gaps["_computed_by"] = "pickbus mcap recover"
                w.add_metadata("sequence_gaps", gaps)
            w.add_metadata("recovery", {
                "source": str(src), "source_bytes": str(rep.size), "complete_bytes": str(rep.good_bytes),
                "truncated": "true" if rep.truncated else "false", "chunks_ok": str(rep.chunks_ok),
                "chunks_bad": str(rep.chunks_bad), "messages": str(sum(counts.values())),
                "errors": json.dumps(rep.errors[:20]),
                "recovered_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            })
        if w.error is not None:
            raise w.error
    return rep, counts
