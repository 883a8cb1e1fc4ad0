"""``pickbus record``: record the bus to an indexed, zstd-chunked MCAP file.

Pipeline: one raw Zenoh subscriber on ``pickbus/<cell>/**`` (or ``--keys``) whose callback only
copies the payload, stamps the receive time on the bus clock and enqueues; a writer thread turns
samples into MCAP messages (one channel per key and encoding, protobuf schema from the default
descriptor pool); a second, lower-priority thread derives the Foxglove channels. The queue is
bounded by bytes (``--queue-mb``, default 1 GiB, about 15 s of a full match): when it is full the
callback waits (backpressure through Zenoh to the publishers, which use congestion control BLOCK)
for up to ``--block-s``; only then is a sample dropped, counted per key, and reported in the status
counters, the log and the file's ``recorder_stats`` metadata. Derived messages never wait: they are
dropped first (``derived_dropped``).

Times: ``log_time`` = receive time on the bus clock. Under a sim clock that is the last
``pickbus/<cell>/clock`` sample extrapolated with the wall clock (times its real-time factor, at
most ``--clock-extrapolate-ms`` past the last tick, never backwards), so 500 Hz messages between
200 Hz clock ticks keep distinct, ordered receive times. ``--time-source auto`` (default) holds
samples back until the time source is known, because the recorder usually starts before the sim:
the first clock sample makes the file sim-timed (samples received before it get that first tick's
time), and if no clock comes within ``--clock-wait`` s (or samples without a clock fill a quarter
of the queue, i.e. a real robot is streaming) the file is wall-timed. ``publish_time`` =
``header.stamp_ns`` and ``sequence`` = ``header.seq`` (low 32 bits) for messages with a pickbus
header (else the log time and 0).

Sequence gaps (``header.seq`` jumping by more than one) are counted per channel and written at
close in the ``sequence_gaps`` metadata record (JSON per topic), with ``recorder_stats``.
"""

from __future__ import annotations

import argparse
import collections
import fnmatch
import hashlib
import json
import logging
import os
import platform
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import zenoh

import pickbus
from pickbus.log import kv
from pickbus.service import ServiceRuntime, add_bus_args
from pickbus.v1 import common_pb2

from .foxglove import FoxgloveDeriver, default_world_path, load_world
from .writer import (
    PROTOBUF,
    McapWriter,
    OutputError,
    WriteFailed,
    descriptor_for,
    encoding_type,
    load_types,
    mcap_library_version,
)

__all__ = [
    "HELP",
    "add_arguments",
    "run",
    "Recorder",
    "RecorderOptions",
    "RecvClock",
    "SeqStats",
    "ByteQueue",
    "header_fields",
    "git_revision",
    "DEFAULT_LATCHED",
    "split_path",
]

HELP = "Record the bus (pickbus/<cell>/**) to an indexed, zstd-chunked MCAP file (Foxglove-ready)."

#: Keys whose last value is state, not a stream (the player re-serves them to late subscribers).
DEFAULT_LATCHED: tuple[str, ...] = (
    "pickbus/*/world/**",
    "pickbus/*/**/camera_info",
    "pickbus/*/**/intrinsics",
    "pickbus/*/**/config",
)

_log = logging.getLogger("pickbus.recorder")
_ITEM_OVERHEAD = 200  # bytes of bookkeeping per queued sample, counted against the budget


# ---------------------------------------------------------------------------------------------
# building blocks
# ---------------------------------------------------------------------------------------------
class RecvClock:
    """Receive times on the bus clock (thread-safe).

    mode ``wall``: wall time. mode ``sim``: the last sim clock tick extrapolated with the wall clock
    (times the real-time factor, at most ``max_extrapolate_ns`` past the tick, never backwards).
    mode ``pending`` (``--time-source auto``/``sim`` before the first clock): :meth:`now_ns` returns
    ``-wall_ns``, a provisional stamp the writer resolves once the source is decided: the first
    clock tick makes it ``sim`` (provisional stamps become that tick's time), :meth:`decide_wall`
    makes it ``wall`` (provisional stamps become their wall time).
    """

    def __init__(self, source: str = "wall", max_extrapolate_ns: int = 50_000_000) -> None:
        if source not in ("auto", "sim", "wall"):
            raise ValueError(f"time source {source!r} is not one of auto, sim, wall")
        self.requested = source
        self.mode = "wall" if source == "wall" else "pending"
        self.max_extrapolate_ns = max_extrapolate_ns
        self.first_sim_ns = 0
        self.reason = "requested" if source == "wall" else ""
        self._cond = threading.Condition()
        self._sim: int | None = None
        self._mono = 0
        self._rtf = 1.0
        self._paused = False
        self._last = 0

    @property
    def source(self) -> str:
        return self.mode

    @property
    def has_sim(self) -> bool:
        return self._sim is not None

    def on_clock(self, sim_ns: int, rtf: float = 1.0, paused: bool = False) -> None:
        with self._cond:
            if self._sim is not None and sim_ns < self._sim - 1_000_000_000:
                self._last = 0  # the sim restarted: time may go back once
            self._sim = int(sim_ns)
            self._mono = time.monotonic_ns()
            self._rtf = rtf if rtf > 0 else 1.0
            self._paused = paused
            if self.mode == "pending":
                self.mode = "sim"
                self.first_sim_ns = int(sim_ns)
                self.reason = "bus clock seen"
                self._last = 0
                self._cond.notify_all()

    def decide_wall(self, reason: str) -> bool:
        """Settle a pending source on wall time (False if it was already decided)."""
        with self._cond:
            if self.mode != "pending" or self.requested == "sim":
                return False
            self.mode = "wall"
            self.reason = reason
            self._cond.notify_all()
            return True

    def wait_decided(self, timeout_s: float) -> bool:
        with self._cond:
            if self.mode == "pending":
                self._cond.wait(timeout_s)
            return self.mode != "pending"

    def resolve(self, t: int) -> int:
        """A provisional (negative) stamp as a log time, once decided; other stamps unchanged."""
        if t >= 0:
            return t
        return self.first_sim_ns if self.mode == "sim" else -t

    def now_ns(self) -> int:
        with self._cond:
            mode = self.mode
            if mode == "pending":
                return -time.time_ns()
            if mode == "wall" or self._sim is None:
                t = time.time_ns()
            else:
                dt = 0 if self._paused else int((time.monotonic_ns() - self._mono) * self._rtf)
                t = self._sim + min(dt, self.max_extrapolate_ns)
            if t < self._last:
                t = self._last
            self._last = t
            return t


@dataclass
class SeqStats:
    """Sequence-number bookkeeping of one channel (from ``header.seq``)."""

    count: int = 0
    first_seq: int = 0
    last_seq: int = 0
    gaps: int = 0           # times the sequence jumped forward by more than one
    missing: int = 0        # messages implied missing by those jumps
    duplicates: int = 0     # seq equal to the previous one (e.g. a latched re-publication)
    out_of_order: int = 0   # seq lower than the previous one (not a restart)
    restarts: int = 0       # seq back to 1 (publisher restarted)

    def update(self, seq: int) -> None:
        self.count += 1
        if seq <= 0:
            return
        if self.first_seq == 0:
            self.first_seq = self.last_seq = seq
            return
        last = self.last_seq
        if seq == last + 1:
            pass
        elif seq > last + 1:
            self.gaps += 1
            self.missing += seq - last - 1
        elif seq == last:
            self.duplicates += 1
        elif seq == 1:
            self.restarts += 1
        else:
            self.out_of_order += 1
        if seq > last or seq == 1:
            self.last_seq = seq

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


class ByteQueue:
    """A FIFO bounded by the total bytes of its items. ``put`` waits up to ``block_s`` for room
    (backpressure) and returns False if it had to give up; ``get_batch`` returns None once the
    queue is closed and empty."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = int(max_bytes)
        self._q: collections.deque[tuple[Any, int]] = collections.deque()
        self._bytes = 0
        self.peak_bytes = 0
        self._cond = threading.Condition()
        self._closed = False

    @property
    def bytes(self) -> int:
        return self._bytes

    def __len__(self) -> int:
        return len(self._q)

    def put(self, item: Any, nbytes: int, block_s: float = 0.0) -> bool:
        with self._cond:
            if self._closed:
                return False
            if self._bytes + nbytes > self.max_bytes and self._q:
                if block_s <= 0:
                    return False
                deadline = time.monotonic() + block_s
                while self._bytes + nbytes > self.max_bytes and self._q and not self._closed:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return False
                    self._cond.wait(left)
                if self._closed:
                    return False
            self._q.append((item, nbytes))
            self._bytes += nbytes
            if self._bytes > self.peak_bytes:
                self.peak_bytes = self._bytes
            self._cond.notify_all()
            return True

    def get_batch(self, max_items: int = 256, timeout_s: float = 0.1) -> list[Any] | None:
        with self._cond:
            if not self._q:
                if self._closed:
                    return None
                self._cond.wait(timeout_s)
                if not self._q:
                    return None if self._closed else []
            out: list[Any] = []
            freed = 0
            while self._q and len(out) < max_items:
                item, n = self._q.popleft()
                out.append(item)
                freed += n
            self._bytes -= freed
            self._cond.notify_all()
            return out

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify_all()


def header_fields(data: bytes) -> tuple[int, int]:
    """(seq, stamp_ns) of a message whose field 1 is a pickbus Header, without decoding the rest;
    (0, 0) if there is none or the bytes are malformed."""
    i, n = 0, len(data)
    try:
        while i < n:
            tag, shift = 0, 0
            while True:
                b = data[i]
                i += 1
                tag |= (b & 0x7F) << shift
                if b < 0x80:
                    break
                shift += 7
            fnum, wt = tag >> 3, tag & 7
            if wt == 2:
                ln, shift = 0, 0
                while True:
                    b = data[i]
                    i += 1
                    ln |= (b & 0x7F) << shift
                    if b < 0x80:
                        break
                    shift += 7
                if fnum == 1:
                    h = common_pb2.Header.FromString(data[i:i + ln])
                    return int(h.seq), int(h.stamp_ns)
                i += ln
            elif wt == 0:
                while data[i] >= 0x80:
                    i += 1
                i += 1
            elif wt == 1:
                i += 8
            elif wt == 5:
                i += 4
            else:
                return 0, 0
    except Exception:
        return 0, 0
    return 0, 0


def _has_header(type_name: str) -> bool:
    desc = descriptor_for(type_name)
    if desc is None:
        return False
    f = desc.fields_by_number.get(1)
    return f is not None and f.name == "header" and f.message_type is not None and \
        f.message_type.full_name == common_pb2.Header.DESCRIPTOR.full_name


def git_revision() -> tuple[str, str]:
    """(revision, dirty) of the source tree pickbus runs from; env PICKBUS_GIT_REVISION wins."""
    env = os.environ.get("PICKBUS_GIT_REVISION")
    if env:
        return env, "unknown"
    root = Path(pickbus.__file__).resolve().parent.parent
    try:
        rev = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=3).stdout.strip()
        if not rev:
            return "unknown", "unknown"
        st = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                            capture_output=True, text=True, timeout=3).stdout.strip()
        return rev, "true" if st else "false"
    except (OSError, subprocess.SubprocessError):
        return "unknown", "unknown"


def split_path(base: Path, index: int, rotating: bool) -> Path:
    """The path of file number ``index``: ``base`` itself, or ``<stem>_<NNN><suffix>`` when rotating."""
    if not rotating:
        return base
    return base.with_name(f"{base.stem}_{index:03d}{base.suffix or '.mcap'}")


def _matches(key: str, globs: tuple[str, ...]) -> bool:
    return any(fnmatch.fnmatchcase(key, g.replace("**", "*")) for g in globs)


# ---------------------------------------------------------------------------------------------
# the recorder
# ---------------------------------------------------------------------------------------------
@dataclass
class RecorderOptions:
    """Everything the recorder needs (built from flags by :func:`options_from_args`)."""

    output: Path
    cell: str = "default"
    key_expr: str = ""
    exclude: tuple[str, ...] = ()
    latched: tuple[str, ...] = DEFAULT_LATCHED
    chunk_size: int = 4 * 1024 * 1024
    chunk_interval_s: float = 1.0
    compression: str = "zstd"
    level: int = 1
    queue_bytes: int = 1024 * 1024 * 1024
    block_s: float = 2.0
    split_bytes: int = 0
    split_s: float = 0.0
    foxglove: bool = True
    image_format: str = "jpeg"
    jpeg_quality: int = 80
    image_hz: float = 0.0
    tf_hz: float = 50.0
    world_path: Path | None = None
    seed: str = ""
    strategy: str = ""
    time_source: str = "auto"
    clock_wait_s: float = 30.0
    extra_metadata: dict[str, str] = field(default_factory=dict)
    make_dirs: bool = True


@dataclass
class _Channel:
    cid: int
    topic: str
    type_name: str
    has_header: bool
    derived: bool
    derive: bool


class Recorder:
    """Queue + writer thread + derived-channel thread around :class:`McapWriter`.

    ``on_sample`` is the Zenoh callback. Call :meth:`start` after creating it (the first file is
    opened in the constructor, so an unwritable path raises :class:`OutputError` at once) and
    :meth:`close` to drain and finish.
    """

    def __init__(self, opts: RecorderOptions, clock: RecvClock | None = None) -> None:
        load_types()
        self.opts = opts
        self.clock = clock or RecvClock(opts.time_source)
        self.clock_key = f"pickbus/{opts.cell}/clock"
        self.queue = ByteQueue(opts.queue_bytes)
        self.rotating = bool(opts.split_bytes or opts.split_s)
        self.files: list[Path] = []
        self.failed: OSError | None = None
        self._lock = threading.Lock()
        self._counts: collections.Counter[str] = collections.Counter()
        self._dropped: collections.Counter[str] = collections.Counter()
        self._seq: dict[tuple[str, str], SeqStats] = {}
        self._file_seq: dict[tuple[str, str], SeqStats] = {}
        self._last_seq: dict[tuple[str, str], int] = {}
        self._excluded: dict[str, bool] = {}
        self._channels: dict[tuple[str, str], _Channel] = {}
        self._file_index = 0
        self._bytes_prev_files = 0
        self._file_t0: int | None = None
        self._truth_seed = ""
        self._started_wall = time.time_ns()
        self._first_recv_wall = 0   # wall ns of the first sample received (throughput figures)
        self._held_bytes = 0        # bytes received while the time source was pending
        self._meta_written = False
        self._last_write_wall = 0   # wall ns when the writer thread last finished a batch
        self._world_text: str | None = None
        self._world: dict[str, Any] | None = None
        if opts.world_path is not None:
            self._world_text = Path(opts.world_path).read_text(encoding="utf-8")
            self._world = load_world(opts.world_path)
        self.deriver: FoxgloveDeriver | None = None
        self._derive_q: collections.deque[tuple[str, str, int, bytes, bool]] = collections.deque()
        self._derive_cond = threading.Condition()
        self._derive_max = 64
        if opts.foxglove:
            fg_world = self._world if self._world is not None else load_world(default_world_path())
            self.deriver = FoxgloveDeriver(fg_world, image_format=opts.image_format,
                                           jpeg_quality=opts.jpeg_quality, image_hz=opts.image_hz,
                                           tf_hz=opts.tf_hz)
        self.git_rev, self.git_dirty = git_revision()
        self.writer = self._open(0)
        self._created = time.monotonic()
        self._writer_thread = threading.Thread(target=self._write_loop, name="recorder-writer", daemon=True)
        self._derive_thread = threading.Thread(target=self._derive_loop, name="recorder-derive", daemon=True)
        self._stopping = threading.Event()

    # -- files -----------------------------------------------------------------------------
    def _open(self, index: int) -> McapWriter:
        path = split_path(self.opts.output, index, self.rotating)
        w = McapWriter(path, chunk_size=self.opts.chunk_size, chunk_interval_s=self.opts.chunk_interval_s,
                       compression=self.opts.compression, level=self.opts.level, profile="",
                       library=f"pickbus-recorder/{pickbus.__version__}; mcap-python/{mcap_library_version()}",
                       make_dirs=self.opts.make_dirs)
        self.files.append(path)
        self._file_index = index
        self._file_t0 = None
        self._channels = {}
        self._file_seq = {}
        self._meta_written = False
        return w

    def start_metadata(self) -> None:
        """Metadata records at the start of a file: software, session, world (written before the
        file's first message, once the time source is known)."""
        self._meta_written = True
        w = self.writer
        rec = {
            "software_version": pickbus.__version__,
            "git_revision": self.git_rev,
            "git_dirty": self.git_dirty,
            "mcap_library": mcap_library_version(),
            "python": platform.python_version(),
            "hostname": socket.gethostname(),
            "cell": self.opts.cell,
            "key_expr": self.opts.key_expr,
            "time_source": self.clock.source,
            "time_source_reason": self.clock.reason,
            "first_sim_ns": str(self.clock.first_sim_ns),
            "file_index": str(self._file_index),
            "compression": self.opts.compression,
            "started_wall_ns": str(time.time_ns()),
            "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
            "argv": " ".join(sys.argv),
            "latched": ",".join(self.opts.latched),
            "derived_foxglove": "true" if self.deriver is not None else "false",
        }
        rec.update(self.opts.extra_metadata)
        w.add_metadata("pickbus", rec)
        w.add_metadata("session", {"seed": self.opts.seed, "strategy": self.opts.strategy})
        if self._world_text is not None and self.opts.world_path is not None:
            w.add_metadata("world", {
                "path": str(self.opts.world_path),
                "sha256": hashlib.sha256(self._world_text.encode()).hexdigest(),
                "yaml": self._world_text,
            })

    def _end_metadata(self) -> list[tuple[str, dict[str, str]]]:
        gaps = {}
        total_gaps = total_missing = 0
        for (key, _enc), st in sorted(self._file_seq.items()):
            gaps[key] = json.dumps(st.as_dict(), sort_keys=True)
            total_gaps += st.gaps
            total_missing += st.missing
        gaps["_total_gaps"] = str(total_gaps)
        gaps["_total_missing"] = str(total_missing)
        stats = {k: str(v) for k, v in self.stats().items()}
        stats["dropped_by_key"] = json.dumps(dict(self._dropped), sort_keys=True)
        stats["ended_utc"] = datetime.now(timezone.utc).isoformat(timespec="seconds")
        stats["time_source"] = self.clock.source
        if self._truth_seed:
            stats["seed_from_sim_truth"] = self._truth_seed
        return [("sequence_gaps", gaps), ("recorder_stats", stats)]

    def _close_file(self) -> None:
        w = self.writer
        if w.closed:  # (a rotation that could not open the next file)
            return
        if not self._meta_written and not w.failed:
            try:
                self.start_metadata()
            except WriteFailed:
                pass
        meta = self._end_metadata()
        while meta and not w.failed:
            try:
                w.add_metadata(*meta[0])
                meta.pop(0)
            except WriteFailed:
                break
        w.close(final_metadata=meta)  # after a failure: one more try, with the summary

    def _rotate(self) -> None:
        self._close_file()
        self._bytes_prev_files += self.writer.stats.bytes_written
        _log.info("rotated", extra=kv(file=str(self.writer.path), bytes=self.writer.stats.bytes_written))
        self.writer = self._open(self._file_index + 1)

    # -- input (Zenoh callback) --------------------------------------------------------------
    def on_sample(self, sample: zenoh.Sample) -> None:
        """The Zenoh callback: copy, stamp, enqueue. Never raises."""
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                self._inc("deletes_ignored")
                return
            key = str(sample.key_expr)
            data = sample.payload.to_bytes()
            enc = str(sample.encoding)
            if key == self.clock_key:
                try:
                    c = common_pb2.Clock.FromString(data)
                    self.clock.on_clock(c.sim_time_ns, c.real_time_factor, c.paused)
                except Exception:
                    pass
            t = self.clock.now_ns()
            if t < 0:  # time source not decided yet: samples are held back
                self._held_bytes += len(data)
                if self._held_bytes > self.queue.max_bytes // 4 and \
                        self.clock.decide_wall("samples without a bus clock filled a quarter of the queue"):
                    _log.info("time source decided", extra=kv(source="wall", reason=self.clock.reason))
            ex = self._excluded.get(key)
            if ex is None:
                ex = self._excluded[key] = _matches(key, self.opts.exclude)
            if ex:
                return
            self._counts["received"] += 1
            if not self._first_recv_wall:
                self._first_recv_wall = time.time_ns()
            if self.failed is not None:
                self._drop(key)
                return
            if not self.queue.put((key, enc, t, data, False), len(data) + _ITEM_OVERHEAD, self.opts.block_s):
                self._drop(key)
        except Exception as exc:  # never kill the Zenoh thread
            self._inc("callback_error")
            _log.warning("callback failed", extra=kv(error=repr(exc)))

    def _inc(self, name: str) -> None:
        """Bump a counter that several threads touch (the hot single-thread ones are bumped inline)."""
        with self._lock:
            self._counts[name] += 1

    def _drop(self, key: str) -> None:
        with self._lock:
            self._counts["dropped"] += 1
            first = self._dropped[key] == 0
            self._dropped[key] += 1
        if first:
            _log.warning("dropping samples", extra=kv(key=key, reason="failed" if self.failed else "queue full",
                                                      queue_bytes=self.queue.bytes))

    # -- writer thread -----------------------------------------------------------------------
    def start(self) -> None:
        self._writer_thread.start()
        if self.deriver is not None:
            self._derive_thread.start()

    def _channel(self, key: str, enc: str, derived: bool) -> _Channel:
        mime, type_name = encoding_type(enc)
        w = self.writer
        schema_id = w.schema_for(type_name) if mime == "application/protobuf" and type_name else 0
        msg_enc = PROTOBUF if schema_id else (mime or "")
        meta = {"zenoh_encoding": enc, "derived": "true" if derived else "false"}
        if not derived:
            parts = key.split("/")
            meta["service"] = parts[2] if len(parts) > 2 else ""
            meta["latched"] = "true" if _matches(key, self.opts.latched) else "false"
        if schema_id == 0:
            self._inc("unknown_type")
            _log.warning("no schema for channel", extra=kv(key=key, encoding=enc))
        cid = w.register_channel(key, msg_enc, schema_id, meta)
        ch = _Channel(cid, key, type_name, bool(schema_id) and _has_header(type_name), derived,
                      (not derived) and self.deriver is not None and FoxgloveDeriver.wants(type_name))
        self._channels[(key, enc)] = ch
        return ch

    def _resolve_time(self, t: int) -> int:
        """Turn a provisional stamp into a log time, waiting (bounded) for the time source."""
        clock = self.clock
        if clock.mode == "pending":
            deadline = self._created + self.opts.clock_wait_s
            while clock.mode == "pending" and not self._stopping.is_set():
                left = deadline - time.monotonic()
                if left <= 0 and clock.decide_wall(f"no bus clock within {self.opts.clock_wait_s:g} s"):
                    break
                clock.wait_decided(max(0.01, min(0.2, left)))
            if clock.mode == "pending":  # stopping before any clock: the held samples keep wall time
                clock.decide_wall("stopped before a bus clock was seen")
            _log.info("time source decided", extra=kv(source=clock.mode, reason=clock.reason,
                                                      first_sim_ns=clock.first_sim_ns))
        return clock.resolve(t)

    def _write_one(self, key: str, enc: str, t: int, data: bytes, derived: bool) -> None:
        if t < 0:
            t = self._resolve_time(t)
        o = self.opts
        if o.split_s and self._file_t0 is not None and t - self._file_t0 >= o.split_s * 1e9:
            self._rotate()  # by duration: this message opens the next file
        if not self._meta_written:
            self.start_metadata()
        ch = self._channels.get((key, enc))
        if ch is None:
            ch = self._channel(key, enc, derived)
        if ch.has_header:
            seq, stamp = header_fields(data)
            ck = (key, enc)
            g = self._seq.get(ck)
            if g is None:
                g = self._seq[ck] = SeqStats()
            g.update(seq)
            f = self._file_seq.get(ck)
            if f is None:
                f = self._file_seq[ck] = SeqStats(first_seq=self._last_seq.get(ck, 0),
                                                  last_seq=self._last_seq.get(ck, 0))
            f.update(seq)
            if seq > 0:
                self._last_seq[ck] = seq
            if ch.type_name == "pickbus.v1.SimTruth" and not self._truth_seed:
                self._truth_seed = self._seed_of(data)
        else:
            seq, stamp = 0, 0
        if self._file_t0 is None:
            self._file_t0 = t
        self.writer.add_message(ch.cid, t, stamp if stamp > 0 else t, seq, data)
        self._counts["derived_written" if derived else "written"] += 1
        if ch.derive:
            self._submit_derive(key, ch.type_name, t, data)
        if o.split_bytes and self.writer.bytes_written >= o.split_bytes:
            self._rotate()  # by size: after the message that filled the file

    @staticmethod
    def _seed_of(data: bytes) -> str:
        from pickbus.v1 import sim_pb2

        try:
            return str(sim_pb2.SimTruth.FromString(data).seed)
        except Exception:
            return ""

    def _write_loop(self) -> None:
        while True:
            batch = self.queue.get_batch()
            if batch is None:
                break
            for key, enc, t, data, derived in batch:
                if self.failed is not None:
                    self._inc("dropped_after_failure")
                    continue
                try:
                    self._write_one(key, enc, t, data, derived)
                except (WriteFailed, OutputError) as exc:  # full disk, or the next rotated file cannot be made
                    self.failed = exc
                    _log.error("recording stopped: write failed", extra=kv(file=str(self.writer.path),
                                                                            error=str(exc)))
                except Exception as exc:
                    self._inc("write_error")
                    _log.warning("cannot write sample", extra=kv(key=key, error=repr(exc)))
            if batch:
                self._last_write_wall = time.time_ns()
            if self.failed is None:
                try:
                    self.writer.flush_if_due()
                except WriteFailed as exc:
                    self.failed = exc
                    _log.error("recording stopped: write failed", extra=kv(file=str(self.writer.path),
                                                                            error=str(exc)))

    # -- derived channels ------------------------------------------------------------------------
    def _submit_derive(self, key: str, type_name: str, t: int, data: bytes) -> None:
        assert self.deriver is not None
        go, with_image = self.deriver.plan(key, type_name, t)
        if not go:
            return
        with self._derive_cond:
            if len(self._derive_q) >= self._derive_max:
                self._inc("derived_dropped")
                return
            self._derive_q.append((key, type_name, t, data, with_image))
            self._derive_cond.notify()

    def _derive_loop(self) -> None:
        assert self.deriver is not None
        while True:
            with self._derive_cond:
                while not self._derive_q and not self._stopping.is_set():
                    self._derive_cond.wait(0.2)
                if not self._derive_q:
                    return
                key, type_name, t, data, with_image = self._derive_q.popleft()
            try:
                derived = self.deriver.derive(key, type_name, t, data, with_image)
            except Exception as exc:
                self._inc("derive_error")
                _log.debug("derive failed", extra=kv(key=key, error=repr(exc)))
                continue
            for topic, msg in derived:
                payload = msg.SerializeToString()
                enc = f"application/protobuf;{msg.DESCRIPTOR.full_name}"
                if not self.queue.put((topic, enc, t, payload, True), len(payload) + _ITEM_OVERHEAD, 0.0):
                    self._inc("derived_dropped")

    # -- lifecycle -------------------------------------------------------------------------------
    def stats(self) -> dict[str, int]:
        """Counters for the status message and the final metadata."""
        out = dict(self._counts)
        out.update({
            "queue_bytes": self.queue.bytes,
            "queue_items": len(self.queue),
            "queue_peak_bytes": self.queue.peak_bytes,
            "queue_max_bytes": self.queue.max_bytes,
            "bytes_written": self._bytes_prev_files + self.writer.stats.bytes_written,
            "files": len(self.files),
            "channels": len(self._channels),
            "seq_gaps": sum(s.gaps for s in self._seq.values()),
            "seq_missing": sum(s.missing for s in self._seq.values()),
            "failed": 1 if self.failed is not None else 0,
            "first_recv_wall_ns": self._first_recv_wall,
            "last_write_wall_ns": self._last_write_wall,
        })
        out.setdefault("dropped", 0)
        out.setdefault("received", 0)
        out.setdefault("written", 0)
        return out

    def close(self, timeout_s: float = 120.0) -> dict[str, int]:
        """Stop accepting, drain the queue, finish the file(s); returns the final counters."""
        self._stopping.set()
        with self._derive_cond:
            self._derive_cond.notify_all()
        if self._derive_thread.is_alive():
            self._derive_thread.join(timeout_s)
        self.queue.close()
        if self._writer_thread.is_alive():
            self._writer_thread.join(timeout_s)
        self._close_file()
        if self.writer.error is not None and self.failed is None:
            self.failed = self.writer.error
        return self.stats()

    def sequence_stats(self) -> dict[str, SeqStats]:
        return {k: v for (k, _e), v in self._seq.items()}


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def _env(name: str, default: str = "") -> str:
    return os.environ.get(name, default)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    g = parser.add_argument_group("recording")
    g.add_argument("-o", "--output", default=_env("PICKBUS_RECORD_OUTPUT") or None,
                   help="MCAP file to create (never overwritten; env PICKBUS_RECORD_OUTPUT; "
                        "default recordings/<cell>-<UTC time>.mcap)")
    g.add_argument("--keys", default=_env("PICKBUS_RECORD_KEYS") or None,
                   help="key expression to record (default pickbus/<cell>/**)")
    g.add_argument("--exclude", nargs="*", default=[], metavar="GLOB", help="keys not to record (globs)")
    g.add_argument("--latched", nargs="*", default=list(DEFAULT_LATCHED), metavar="GLOB",
                   help="keys marked latched for the player (default: %(default)s)")
    g.add_argument("--duration", type=float, default=0.0, help="stop after this many wall seconds (0 = until SIGTERM)")
    g.add_argument("--world", default=_env("PICKBUS_WORLD") or None,
                   help="world config YAML stored in the 'world' metadata record (env PICKBUS_WORLD)")
    g.add_argument("--seed", default=_env("PICKBUS_SEED"), help="match seed for the metadata (env PICKBUS_SEED)")
    g.add_argument("--strategy", default=_env("PICKBUS_STRATEGY"),
                   help="strategy name for the metadata (env PICKBUS_STRATEGY)")
    g.add_argument("--meta", nargs="*", default=[], metavar="K=V", help="extra key=value pairs for the metadata")
    g.add_argument("--time-source", choices=("auto", "sim", "wall"), default=_env("PICKBUS_RECORD_TIME", "auto"),
                   help="log-time clock. auto (default): hold samples until the bus clock appears, then sim "
                        "time; wall time if none within --clock-wait s (or once held samples fill a quarter "
                        "of the queue). sim: always wait for the clock. wall: wall clock (env PICKBUS_RECORD_TIME)")
    g.add_argument("--clock-wait", type=float, default=30.0,
                   help="auto: wall seconds to wait for a bus clock before settling on wall time")
    g.add_argument("--clock-extrapolate-ms", type=float, default=50.0,
                   help="max extrapolation of the sim clock between ticks (ms)")
    f = parser.add_argument_group("file")
    f.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    f.add_argument("--zstd-level", type=int, default=1,
                   help="zstd level (1 = fast: noisy 800x448 images at 60 Hz need > 60 MB/s on one core)")
    f.add_argument("--chunk-mb", type=float, default=4.0, help="uncompressed chunk size (MB)")
    f.add_argument("--chunk-s", type=float, default=1.0,
                   help="close a chunk after this many wall seconds (bounds what SIGKILL loses)")
    f.add_argument("--split-mb", type=float, default=0.0, help="rotate to a new file after this many MB (0 = off)")
    f.add_argument("--split-s", type=float, default=0.0,
                   help="rotate to a new file after this many seconds of log time (0 = off)")
    f.add_argument("--queue-mb", type=float, default=float(_env("PICKBUS_RECORD_QUEUE_MB", "1024")),
                   help="byte budget of the receive queue (env PICKBUS_RECORD_QUEUE_MB)")
    f.add_argument("--block-s", type=float, default=2.0,
                   help="how long a full queue holds back the bus before a sample is dropped")
    x = parser.add_argument_group("foxglove (derived channels)")
    x.add_argument("--no-foxglove", action="store_true", help="do not add derived foxglove.* channels")
    x.add_argument("--fg-images", choices=("jpeg", "png", "raw", "off"), default="jpeg")
    x.add_argument("--fg-jpeg-quality", type=int, default=80)
    x.add_argument("--fg-image-hz", type=float, default=0.0, help="derived image rate per camera (0 = every image)")
    x.add_argument("--fg-tf-hz", type=float, default=50.0, help="arm link frames rate per arm (0 = every state)")


def options_from_args(args: argparse.Namespace, cell: str) -> RecorderOptions:
    out = args.output or f"recordings/{cell}-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}.mcap"
    extra = {}
    for kvp in args.meta:
        k, _, v = kvp.partition("=")
        extra[k] = v
    return RecorderOptions(
        output=Path(out), cell=cell, key_expr=args.keys or f"pickbus/{cell}/**", exclude=tuple(args.exclude),
        latched=tuple(args.latched), chunk_size=int(args.chunk_mb * 1024 * 1024), chunk_interval_s=args.chunk_s,
        compression=args.compression, level=args.zstd_level, queue_bytes=int(args.queue_mb * 1024 * 1024),
        block_s=args.block_s, split_bytes=int(args.split_mb * 1024 * 1024), split_s=args.split_s,
        foxglove=not args.no_foxglove, image_format=args.fg_images, jpeg_quality=args.fg_jpeg_quality,
        image_hz=args.fg_image_hz, tf_hz=args.fg_tf_hz, world_path=Path(args.world) if args.world else None,
        seed=args.seed, strategy=args.strategy, time_source=args.time_source, clock_wait_s=args.clock_wait,
        extra_metadata=extra)


def run(args: argparse.Namespace) -> int:
    from pickbus.bus.config import BusConfig
    from pickbus.log import setup_logging

    setup_logging("recorder", args.log_level, args.log_format)
    cell = BusConfig.from_env(cell=args.cell).cell
    opts = options_from_args(args, cell)
    clock = RecvClock(args.time_source, int(args.clock_extrapolate_ms * 1e6))
    try:
        rec = Recorder(opts, clock)
    except (OutputError, OSError) as exc:
        print(f"pickbus record: error: {exc}", file=sys.stderr)
        _log.error("cannot record", extra=kv(output=str(opts.output), error=str(exc)))
        return 2
    phase = ["starting"]
    holder: list[ServiceRuntime] = []

    def status() -> common_pb2.ServiceStatus:
        st = common_pb2.ServiceStatus.RUNNING if rec.failed is None else common_pb2.ServiceStatus.FAULT
        ph = phase[0]
        if ph == "recording" and clock.mode == "pending":
            ph = "waiting_for_clock"  # samples are held until the time source is known
        return holder[0].node.status_message(state=st, phase=ph, last_error=str(rec.failed or ""),
                                             extra=rec.stats().items())

    try:
        rt = ServiceRuntime("recorder", args, clock=False, status_fn=status)
    except Exception as exc:  # no bus: do not leave an empty recording behind
        rec.close()
        for f in rec.files:
            f.unlink(missing_ok=True)
        print(f"pickbus record: error: {exc}", file=sys.stderr)
        return 2
    holder.append(rt)
    rc = 0
    try:
        node_clock = rt.node.clock

        def feed_node_clock(sample: zenoh.Sample) -> None:
            rec.on_sample(sample)
            if clock.mode == "sim" and str(sample.key_expr) == rec.clock_key:
                node_clock.update(clock.now_ns())  # status stamps follow the sim too

        rec.start()
        sub = rt.node.session.declare_subscriber(opts.key_expr, feed_node_clock)
        phase[0] = "recording"
        rt.log.info("recording", extra=kv(file=str(rec.writer.path), keys=opts.key_expr, time_source=clock.source,
                                          foxglove=rec.deriver is not None))
        deadline = time.monotonic() + args.duration if args.duration > 0 else None
        last_report = time.monotonic()
        while not rt.stop.is_set():
            rt.stop.wait(0.2)
            if rec.failed is not None:
                rc = 3
                break
            if deadline is not None and time.monotonic() >= deadline:
                break
            if time.monotonic() - last_report >= 10.0:
                last_report = time.monotonic()
                s = rec.stats()
                rt.log.info("progress", extra=kv(received=s["received"], written=s["written"], dropped=s["dropped"],
                                                 queue_mb=round(s["queue_bytes"] / 1e6, 1),
                                                 mb_written=round(s["bytes_written"] / 1e6, 1)))
        phase[0] = "stopping"
        sub.undeclare()
        stats = rec.close()
        if rec.failed is not None:
            rc = 3
            print(f"pickbus record: error: {rec.failed}", file=sys.stderr)
        rt.log.info("recorded", extra=kv(paths=[str(p) for p in rec.files], **stats))
    finally:
        rt.close()
    return rc
