"""``pickbus record``: record the bus to an indexed, zstd-chunked MCAP file (the CLI verb).

What the recording holds and how (queue, times, sequence gaps, derived channels):
:mod:`.recorder`; the services it lost sight of (``recorder/gap``, counted ``gaps`` in its status):
:mod:`.gaps`. Flags fall back to ``PICKBUS_RECORD_*`` environment variables.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

import zenoh

from pickbus.bus import keys
from pickbus.log import kv
from pickbus.mcap.writer import OutputError
from pickbus.service import ServiceRuntime
from services.recorder.gaps import GapMarker
from services.recorder.options import RecorderOptions
from services.recorder.recorder import Recorder
from services.recorder.recv_clock import RecvClock
from services.recorder.settings import RecordSettings
from pickbus.v1 import common_pb2

__all__ = ["HELP", "add_arguments", "options_from_args", "output_path", "run"]

HELP = "Record the bus (pickbus/<cell>/**) to an indexed, zstd-chunked MCAP file (Foxglove-ready)."

_log = logging.getLogger("pickbus.recorder")


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
#: the settings this verb reads (``pickbus config``)
SETTINGS = RecordSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    RecordSettings.add_arguments(parser)


def output_path(output: str | None, cell: str, now: datetime | None = None) -> Path:
    """The file this start records to: ``output`` itself when it names a file; in a folder (``output``
    an existing directory or ending in ``/``; default ``recordings/``) a new ``<cell>-<UTC time>.mcap``,
    numbered ``-1``, ``-2``, ... when that name is taken (two starts in one second)."""
    if output and not (output.endswith(("/", os.sep)) or Path(output).is_dir()):
        return Path(output)
    folder = Path(output or "recordings")
    stem = f"{cell}-{(now or datetime.now(timezone.utc)).strftime('%Y%m%dT%H%M%SZ')}"
    path, n = folder / f"{stem}.mcap", 0
    while path.exists():
        n += 1
        path = folder / f"{stem}-{n}.mcap"
    return path


def options_from_args(args: RecordSettings, cell: str) -> RecorderOptions:
    out = output_path(args.output, cell)
    extra = {}
    for kvp in args.meta:
        k, _, v = kvp.partition("=")
        extra[k] = v
    return RecorderOptions(
        output=out, cell=cell, key_expr=args.keys or keys.cell_keys(cell), exclude=tuple(args.exclude),
        latched=tuple(args.latched), chunk_size=int(args.chunk_mb * 1024 * 1024), chunk_interval_s=args.chunk_s,
        compression=args.compression, level=args.zstd_level, queue_bytes=int(args.queue_mb * 1024 * 1024),
        block_s=args.block_s, split_bytes=int(args.split_mb * 1024 * 1024), split_s=args.split_s,
        foxglove=not args.no_foxglove, image_format=args.fg_images, jpeg_quality=args.fg_jpeg_quality,
        image_hz=args.fg_image_hz, tf_hz=args.fg_tf_hz, world_path=Path(args.world) if args.world else None,
        seed=args.seed, strategy=args.strategy, time_source=args.time_source, clock_wait_s=args.clock_wait,
        git_revision=args.git_revision, extra_metadata=extra)


def run(ns: argparse.Namespace) -> int:
    from pickbus.bus.config import BusConfig
    from pickbus.log import setup_logging

    args = RecordSettings.from_args(ns)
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
    marker: list[GapMarker] = []

    def status() -> common_pb2.ServiceStatus:
        st = common_pb2.ServiceStatus.RUNNING if rec.failed is None else common_pb2.ServiceStatus.FAULT
        ph = phase[0]
        if ph == "recording" and clock.mode == "pending":
            ph = "waiting_for_clock"  # samples are held until the time source is known
        extra = {**rec.stats(), "gaps": marker[0].gaps if marker else 0}
        return holder[0].node.status_message(state=st, phase=ph, last_error=str(rec.failed or ""),
                                             extra=extra.items())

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
        marker.append(GapMarker(rt.node, clock.now_ns))   # after the subscriber: its puts are recorded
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
        marker[0].close()
        sub.undeclare()
        stats = rec.close()
        if rec.failed is not None:
            rc = 3
            print(f"pickbus record: error: {rec.failed}", file=sys.stderr)
        rt.log.info("recorded", extra=kv(paths=[str(p) for p in rec.files], **stats))
    finally:
        rt.close()
    return rc
