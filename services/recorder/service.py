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
from pickbus.mcap.channels import DEFAULT_LATCHED
from pickbus.mcap.writer import OutputError
from pickbus.service import ServiceRuntime, add_bus_args
from services.recorder.gaps import GapMarker
from services.recorder.options import RecorderOptions
from services.recorder.recorder import Recorder
from services.recorder.recv_clock import RecvClock
from pickbus.v1 import common_pb2

__all__ = ["HELP", "add_arguments", "options_from_args", "output_path", "run"]

HELP = "Record the bus (pickbus/<cell>/**) to an indexed, zstd-chunked MCAP file (Foxglove-ready)."

_log = logging.getLogger("pickbus.recorder")


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def _env(name: str, default: str = "") -> str:
    return os.environ.get(name, default)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    g = parser.add_argument_group("recording")
    g.add_argument("-o", "--output", default=_env("PICKBUS_RECORD_OUTPUT") or None,
                   help="MCAP file to create (never overwritten), or a folder (an existing one, or a path ending "
                        "in /) where each start writes a new <cell>-<UTC time>[-N].mcap, so a restarted recorder "
                        "never fails on its own output (env PICKBUS_RECORD_OUTPUT; default recordings/)")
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


def options_from_args(args: argparse.Namespace, cell: str) -> RecorderOptions:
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
