"""The recorder: bus samples -> a byte-bounded queue -> a writer thread -> MCAP file(s).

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

import collections
import hashlib
import json
import logging
import platform
import socket
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import zenoh
from google.protobuf.message import DecodeError

import pickbus
from pickbus.bus import keys
from pickbus.bus.wire import PROTOBUF_MIME, encoding_string, has_header, load_types, parse_encoding, read_header
from pickbus.log import kv
from pickbus.mcap.channels import channel_metadata, matches_any, message_encoding
from pickbus.mcap.seq_stats import SeqStats, gaps_record
from pickbus.mcap.writer import McapWriter, OutputError, WriteFailed, mcap_library_version
from services.recorder.byte_queue import ByteQueue
from services.recorder.options import RecorderOptions, split_path
from services.recorder.provenance import git_revision
from services.recorder.recv_clock import RecvClock
from pickbus.v1 import common_pb2
from pickbus.viz.foxglove import FoxgloveDeriver, default_world_path, load_world

__all__ = ["Recorder"]

_log = logging.getLogger("pickbus.recorder")
_ITEM_OVERHEAD = 200  # bytes of bookkeeping per queued sample, counted against the budget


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
        self.clock_key = keys.CLOCK.expr(opts.cell)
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
        self.git_rev, self.git_dirty = git_revision(opts.git_revision)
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
        gaps = gaps_record((key, st) for (key, _enc), st in sorted(self._file_seq.items()))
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
                ex = self._excluded[key] = matches_any(key, self.opts.exclude)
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
        mime, type_name = parse_encoding(enc)
        w = self.writer
        schema_id = w.schema_for(type_name) if mime == PROTOBUF_MIME and type_name else 0
        msg_enc = message_encoding(mime, schema_id)
        meta = channel_metadata(key, enc, derived, self.opts.latched)
        if schema_id == 0:
            self._inc("unknown_type")
            _log.warning("no schema for channel", extra=kv(key=key, encoding=enc))
        cid = w.register_channel(key, msg_enc, schema_id, meta)
        ch = _Channel(cid, key, type_name, bool(schema_id) and has_header(type_name), derived,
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
            seq, stamp = read_header(data)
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
            except DecodeError:  # bytes that are not the type their encoding names (recorded as they came)
                self._inc("derive_decode_error")
                continue
            except Exception as exc:
                self._inc("derive_error")
                _log.debug("derive failed", extra=kv(key=key, error=repr(exc)))
                continue
            for topic, msg in derived:
                payload = msg.SerializeToString()
                enc = encoding_string(msg)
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
