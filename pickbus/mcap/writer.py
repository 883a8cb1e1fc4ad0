"""A crash-tolerant MCAP writer built on the ``mcap`` library's record classes (protobuf schemas
from the type registry in :mod:`pickbus.bus.wire`).

:class:`McapWriter` is a context manager that

* refuses to overwrite: the file is created with ``O_EXCL`` (an existing file raises
  :class:`OutputExists`; a missing or unwritable folder raises :class:`OutputError`, both before
  anything is written);
* writes schemas and channels as top-level records the moment they are registered (so a file cut
  off by SIGKILL still knows every channel whose messages survived), messages into zstd (or lz4, or
  uncompressed) chunks of at most ``chunk_size`` bytes or ``chunk_interval_s`` wall seconds,
  each chunk followed by its message indexes;
* writes every chunk with one ``write`` call straight to the file descriptor (no user-space
  buffer): once a chunk is complete it is in the kernel and survives the process being killed;
* on a failed write (full disk, quota, file-size limit) truncates the file back to the end of the
  last complete record, so what was written stays intact, marks itself failed, raises
  :class:`DiskFull` (or :class:`WriteFailed`), and on :meth:`close` still tries to write a summary
  of the complete chunks; if even that fails, the file is a clean prefix that
  ``pickbus mcap recover`` turns into an indexed file;
* on close writes the summary section: schemas, channels, statistics, chunk indexes, metadata
  indexes and summary offsets, then the footer, and fsyncs.

Schemas are ``protobuf`` FileDescriptorSets of the message's file and all its dependencies
(dependencies first), so any reader can build the message classes from the file alone.

Inputs: schemas (or a protobuf type name, :meth:`McapWriter.schema_for`), channels, messages
(channel id, log time, publish time, sequence, bytes) and metadata records. Output: one MCAP file,
and :class:`WriterStats` of what is committed to it.

>>> with McapWriter("/tmp/x.mcap") as w:                                  # doctest: +SKIP
...     sid = w.schema_for(JointState.DESCRIPTOR.full_name)
...     cid = w.register_channel("pickbus/c/robot/red/joint_state", "protobuf", sid)
...     w.add_message(cid, log_time=1, publish_time=1, sequence=1, data=b"...")
...     w.add_metadata("session", {"seed": "7"})
"""

from __future__ import annotations

import errno
import os
import struct
import threading
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Callable, Iterable, Sequence, cast

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from pickbus.bus.wire import descriptor_for, file_descriptor_set
from pickbus.errors import StorageError

__all__ = [
    "McapWriter",
    "WriterStats",
    "OutputError",
    "OutputExists",
    "WriteFailed",
    "DiskFull",
    "MAGIC",
    "PROTOBUF",
    "mcap_library_version",
]

MAGIC = b"\x89MCAP0\r\n"
PROTOBUF = "protobuf"  # the MCAP message encoding (and schema encoding) of protobuf channels
_DISK_FULL_ERRNOS = {errno.ENOSPC, errno.EFBIG, errno.EDQUOT}
_MSG_HDR = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time
_CHUNK_HDR = struct.Struct("<BQQQQI")  # opcode, length, start, end, uncompressed size, uncompressed crc


# --------------------------------------------------------------------------------------------
# errors
# --------------------------------------------------------------------------------------------
class _CleanOSError(StorageError):
    """A :class:`~pickbus.errors.StorageError` (so both a PickbusError and an OSError) whose text is
    its message alone."""

    def __str__(self) -> str:
        return str(self.strerror) if self.strerror else super().__str__()


class OutputError(_CleanOSError):
    """The output file cannot be created (missing folder, not a folder, permission, ...)."""


class OutputExists(OutputError):
    """The output file exists already; the writer never overwrites."""


class WriteFailed(_CleanOSError):
    """A write to an open recording failed; the file was truncated to its last complete record."""


class DiskFull(WriteFailed):
    """No space left (ENOSPC), quota exceeded (EDQUOT) or file-size limit reached (EFBIG)."""


def mcap_library_version() -> str:
    try:
        from importlib.metadata import version

        return version("mcap")
    except Exception:
        return "unknown"


# --------------------------------------------------------------------------------------------
# writer
# --------------------------------------------------------------------------------------------
@dataclass
class WriterStats:
    """What has been committed to the file (complete records only)."""

    messages: int = 0
    chunks: int = 0
    bytes_written: int = 0
    uncompressed_bytes: int = 0
    channel_counts: dict[int, int] = field(default_factory=dict)
    start_time: int = 0
    end_time: int = 0


class _Chunk:
    """Messages of the chunk being built: raw record pieces plus per-channel message indexes."""

    __slots__ = ("pieces", "size", "indexes", "start", "end", "count", "counts", "opened")

    def __init__(self) -> None:
        self.pieces: list[bytes] = []
        self.size = 0
        self.indexes: dict[int, list[int]] = {}
        self.start = 0
        self.end = 0
        self.count = 0
        self.counts: dict[int, int] = {}
        self.opened = time.monotonic()


class McapWriter:
    """Write one MCAP file; see the module docstring for the guarantees.

    path: the file to create (must not exist; its folder must exist unless ``make_dirs``).
    chunk_size: uncompressed bytes after which a chunk is closed (a bigger message closes it at once).
    chunk_interval_s: wall seconds after which a non-empty chunk is closed at the next message or
        :meth:`flush_if_due` (bounds what a SIGKILL can lose).
    compression: ``zstd`` (default), ``lz4`` or ``none``.
    level: zstd level (1..19; 3 is zstd's default).
    """

    def __init__(self, path: str | os.PathLike[str], *, chunk_size: int = 4 * 1024 * 1024,
                 chunk_interval_s: float = 1.0, compression: str = "zstd", level: int = 3,
                 profile: str = "", library: str | None = None, make_dirs: bool = False,
                 fsync_on_close: bool = True) -> None:
        self.path = Path(path)
        self.chunk_size = int(chunk_size)
        self.chunk_interval_s = float(chunk_interval_s)
        self.fsync_on_close = fsync_on_close
        if compression not in ("zstd", "lz4", "none", ""):
            raise ValueError(f"compression {compression!r} is not one of zstd, lz4, none")
        self.compression = "" if compression in ("none", "") else compression
        self._compress = self._make_compressor(self.compression, level)
        self.stats = WriterStats()
        self.error: OSError | None = None
        self._schemas: dict[int, Schema] = {}
        self._schema_by_name: dict[tuple[str, str], int] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._metadata_count = 0
        self._chunk = _Chunk()
        self._closed = False
        self._finished = False
        self._lock = threading.RLock()
        if make_dirs:
            try:
                self.path.parent.mkdir(parents=True, exist_ok=True)
            except OSError as exc:
                raise OutputError(exc.errno, f"cannot create folder {self.path.parent}: {exc.strerror or exc}",
                                  str(self.path.parent)) from None
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o644)
        except FileExistsError:
            raise OutputExists(errno.EEXIST, f"refusing to overwrite existing file {self.path}",
                               str(self.path)) from None
        except OSError as exc:
            raise OutputError(exc.errno, f"cannot create {self.path}: {exc.strerror or exc}", str(self.path)) from None
        self._offset = 0
        lib = library or f"pickbus-recorder; mcap-python/{mcap_library_version()}"
        rb = RecordBuilder()
        Header(profile=profile, library=lib).write(rb)
        try:
            self._write(MAGIC + rb.end())
        except WriteFailed:
            self._closed = True
            os.close(self._fd)
            raise

    # -- low level -------------------------------------------------------------------------
    @staticmethod
    def _make_compressor(kind: str, level: int) -> Callable[[bytes], bytes] | None:
        if kind == "zstd":
            import zstandard

            cctx = zstandard.ZstdCompressor(level=level)
            return cast(Callable[[bytes], bytes], cctx.compress)
        if kind == "lz4":
            import lz4.frame

            return cast(Callable[[bytes], bytes], lz4.frame.compress)
        return None

    def _write(self, data: bytes | bytearray | memoryview) -> None:
        """Write all of ``data`` or nothing: on failure truncate back and raise WriteFailed/DiskFull."""
        if self.error is not None:
            raise self.error
        view = memoryview(data)
        start = self._offset
        try:
            while view:
                n = os.write(self._fd, view)
                view = view[n:]
        except OSError as exc:
            try:
                os.ftruncate(self._fd, start)
                os.lseek(self._fd, start, os.SEEK_SET)
            except OSError:
                pass
            cls = DiskFull if exc.errno in _DISK_FULL_ERRNOS else WriteFailed
            what = "disk full" if cls is DiskFull else "write failed"
            err = cls(exc.errno, f"{what} writing {self.path} at byte {start}: {exc.strerror or exc}; "
                                 f"the file keeps its {start} bytes of complete records", str(self.path))
            self.error = err
            raise err from None
        self._offset = start + len(data)
        self.stats.bytes_written = self._offset

    @property
    def failed(self) -> bool:
        return self.error is not None

    @property
    def bytes_written(self) -> int:
        """Bytes in the file plus the uncompressed chunk in progress."""
        return self._offset + self._chunk.size

    # -- registration ------------------------------------------------------------------------
    def register_schema(self, name: str, data: bytes, encoding: str = PROTOBUF) -> int:
        """Add a schema (deduplicated by name + encoding); returns its id (>= 1)."""
        with self._lock:
            key = (name, encoding)
            sid = self._schema_by_name.get(key)
            if sid is not None:
                return sid
            sid = len(self._schemas) + 1
            schema = Schema(id=sid, name=name, encoding=encoding, data=data)
            rb = RecordBuilder()
            schema.write(rb)
            self._write(rb.end())
            self._schemas[sid] = schema
            self._schema_by_name[key] = sid
            return sid

    def schema_for(self, type_name: str) -> int:
        """Schema id for a protobuf type known to the default pool; 0 if the type is unknown."""
        desc = descriptor_for(type_name)
        if desc is None:
            return 0
        return self.register_schema(type_name, file_descriptor_set(desc), PROTOBUF)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        """Add a channel; returns its id (>= 1)."""
        with self._lock:
            if schema_id and schema_id not in self._schemas:
                raise ValueError(f"unknown schema id {schema_id}")
            cid = len(self._channels) + 1
            if cid > 0xFFFF:
                raise ValueError("an MCAP file holds at most 65535 channels")
            ch = Channel(id=cid, topic=topic, message_encoding=message_encoding, schema_id=schema_id,
                         metadata=dict(metadata or {}))
            rb = RecordBuilder()
            ch.write(rb)
            self._write(rb.end())
            self._channels[cid] = ch
            return cid

    @property
    def channels(self) -> dict[int, Channel]:
        return dict(self._channels)

    # -- data --------------------------------------------------------------------------------
    def add_message(self, channel_id: int, log_time: int, publish_time: int, sequence: int,
                    data: bytes) -> None:
        """Append a message to the chunk in progress (closing the chunk when full or due)."""
        with self._lock:
            if self._closed:
                raise ValueError("writer is closed")
            if self.error is not None:
                raise self.error
            c = self._chunk
            log_time = max(0, int(log_time))
            rec = _MSG_HDR.pack(Opcode.MESSAGE, 22 + len(data), channel_id, int(sequence) & 0xFFFFFFFF,
                                log_time, max(0, int(publish_time)))
            idx = c.indexes.get(channel_id)
            if idx is None:
                idx = c.indexes[channel_id] = []
            idx.append(log_time)
            idx.append(c.size)
            if c.count == 0:
                c.start = c.end = log_time
                c.opened = time.monotonic()
            else:
                if log_time < c.start:
                    c.start = log_time
                if log_time > c.end:
                    c.end = log_time
            c.pieces.append(rec)
            c.pieces.append(data)
            c.size += len(rec) + len(data)
            c.count += 1
            c.counts[channel_id] = c.counts.get(channel_id, 0) + 1
            if c.size >= self.chunk_size or time.monotonic() - c.opened >= self.chunk_interval_s:
                self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a Metadata record (top level, indexed in the summary)."""
        with self._lock:
            if self._closed:
                raise ValueError("writer is closed")
            rb = RecordBuilder()
            Metadata(name=name, metadata={str(k): str(v) for k, v in data.items()}).write(rb)
            rec = rb.end()
            offset = self._offset
            self._write(rec)
            self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(rec), name=name))
            self._metadata_count += 1

    def flush(self) -> None:
        """Close the chunk in progress (if any) so everything so far is on disk."""
        with self._lock:
            if self.error is None:
                self._finish_chunk()

    def flush_if_due(self) -> None:
        """Close the chunk in progress if it is older than ``chunk_interval_s``."""
        with self._lock:
            c = self._chunk
            if c.count and self.error is None and time.monotonic() - c.opened >= self.chunk_interval_s:
                self._finish_chunk()

    def _finish_chunk(self) -> None:
        c = self._chunk
        if c.count == 0:
            return
        self._chunk = _Chunk()
        raw = b"".join(c.pieces)
        c.pieces.clear()
        crc = zlib.crc32(raw)
        body = self._compress(raw) if self._compress is not None else raw
        comp = self.compression.encode()
        length = 8 + 8 + 8 + 4 + 4 + len(comp) + 8 + len(body)
        head = _CHUNK_HDR.pack(Opcode.CHUNK, length, c.start, c.end, len(raw), crc)
        head += struct.pack("<I", len(comp)) + comp + struct.pack("<Q", len(body))
        chunk_start = self._offset
        chunk_len = len(head) + len(body)
        # message indexes follow the chunk; offsets are absolute file offsets of each index record
        idx_offsets: dict[int, int] = {}
        pos = chunk_start + chunk_len
        idx_parts: list[bytes] = []
        for cid in sorted(c.indexes):
            entries = c.indexes[cid]
            n = len(entries)
            rec = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 2 + 4 + 8 * n, cid, 8 * n) + struct.pack(f"<{n}Q", *entries)
            idx_offsets[cid] = pos
            pos += len(rec)
            idx_parts.append(rec)
        idx_bytes = b"".join(idx_parts)
        self._write(b"".join((head, body, idx_bytes)))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=c.start, message_end_time=c.end, chunk_start_offset=chunk_start,
            chunk_length=chunk_len, message_index_offsets=idx_offsets, message_index_length=len(idx_bytes),
            compression=self.compression, compressed_size=len(body), uncompressed_size=len(raw)))
        s = self.stats
        if s.messages == 0:
            s.start_time, s.end_time = c.start, c.end
        else:
            s.start_time = min(s.start_time, c.start)
            s.end_time = max(s.end_time, c.end)
        s.messages += c.count
        s.chunks += 1
        s.uncompressed_bytes += len(raw)
        for cid, n in c.counts.items():
            s.channel_counts[cid] = s.channel_counts.get(cid, 0) + n

    # -- finish ------------------------------------------------------------------------------
    def _summary_bytes(self, summary_start: int) -> tuple[bytes, int]:
        """The summary section (and the offset of its summary-offset group)."""
        rb = RecordBuilder()
        offsets: list[SummaryOffset] = []

        def group(opcode: int, records: Iterable[object]) -> None:
            start = rb.count
            wrote = False
            for r in records:
                r.write(rb)  # type: ignore[attr-defined]
                wrote = True
            if wrote:
                offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                             group_length=rb.count - start))

        s = self.stats
        group(Opcode.SCHEMA, self._schemas.values())
        group(Opcode.CHANNEL, self._channels.values())
        group(Opcode.STATISTICS, [Statistics(
            message_count=s.messages, schema_count=len(self._schemas), channel_count=len(self._channels),
            attachment_count=0, metadata_count=self._metadata_count, chunk_count=s.chunks,
            message_start_time=s.start_time, message_end_time=s.end_time,
            channel_message_counts={cid: s.channel_counts.get(cid, 0) for cid in self._channels})])
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        offset_start = summary_start + rb.count
        for o in offsets:
            o.write(rb)
        return rb.end(), offset_start

    def close(self, final_metadata: Sequence[tuple[str, dict[str, str]]] = ()) -> None:
        """Close the last chunk, write ``final_metadata`` and the summary and footer (best effort
        after a failure: the complete chunks still get a summary).

        Never raises for a write failure at this point: :attr:`error` tells what went wrong and the
        file is left as a clean prefix of complete records.
        """
        with self._lock:
            if self._closed:
                return
            prev_error = self.error
            if prev_error is None:
                try:
                    self._finish_chunk()
                except WriteFailed as exc:
                    prev_error = exc
            # after a failure the chunk in progress is lost, but the complete ones get a summary
            self.error = None
            try:
                for name, data in final_metadata:
                    self.add_metadata(name, data)
            except WriteFailed as exc:
                prev_error = prev_error or exc
                self.error = None
            self._closed = True
            try:
                rb = RecordBuilder()
                DataEnd(data_section_crc=0).write(rb)
                data_end = rb.end()
                summary_start = self._offset + len(data_end)
                summary, offset_start = self._summary_bytes(summary_start)
                crc = zlib.crc32(summary)
                crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start if summary else 0,
                                             offset_start), crc)
                rb = RecordBuilder()
                Footer(summary_start=summary_start if summary else 0, summary_offset_start=offset_start,
                       summary_crc=crc).write(rb)
                self._write(data_end + summary + rb.end() + MAGIC)
                self._finished = True
                if self.fsync_on_close:
                    try:
                        os.fsync(self._fd)
                    except OSError:
                        pass
            except WriteFailed as exc:
                prev_error = prev_error or exc
            finally:
                self.error = prev_error
                os.close(self._fd)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def finished(self) -> bool:
        """True once the summary and footer are written (a valid, indexed file)."""
        return self._finished

    def __enter__(self) -> "McapWriter":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
