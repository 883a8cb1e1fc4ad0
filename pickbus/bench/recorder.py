"""``pickbus bench recorder [--json]``: how fast the recorder writes, whether it loses anything in
a full-rate session, how faithfully the player reproduces timing, and how big the files get.

Everything runs for real: a ``pickbus router`` process on a free port, ``pickbus record`` and
``pickbus play`` as processes, and a traffic generator process (``--role publisher``) that
publishes what ``pickbus sim`` will publish for two arms (joint state 500 Hz, gripper state 50 Hz,
camera images 800x448 RGB8 at 30 Hz with intrinsics, the bus clock at 200 Hz, sim truth at 10 Hz,
status at 1 Hz), with images drawn like a render (gradients, blocks, tags, mild sensor noise so
the compression ratio is not flattering).

Phases:

1. writer: the recorder's queue -> writer thread -> file path in-process (no bus), fed as fast as
   it drains with the image/state mix: ``writer_throughput_mb_s``.
2. bus: the generator publishes the same mix as fast as the bus lets it (``--speed max``) to the
   recorder process through the router for a few seconds: ``throughput_mb_s`` /
   ``throughput_msgs_s`` (end to end, received and written), with the drops (must be 0).
3. session: a full-rate session of ``--session-s`` seconds of sim time (default 60) at
   ``--speed`` (sim seconds per wall second): ``lost_messages`` = published - recorded (must be 0),
   sequence gaps, ``file_mb_per_min``.
4. playback: ``pickbus play --rate 1`` of a ``--play-s`` slice of the session into another cell,
   received by this process: ``timing_err_p50_ms`` / ``timing_err_p99_ms`` = percentiles of
   | replayed interval - recorded interval | between consecutive messages.

The last stdout line with ``--json`` is one JSON object with all figures.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pickbus.bus import keys
from pickbus.launch import terminate
from pickbus.testing.match_runner import CLI, MatchRunner
from pickbus.testing.traffic import H, W, SimTraffic, make_frames

HELP = "Recorder benchmark: write throughput, losses in a full-rate session, playback timing, file size."

__all__ = ["HELP", "add_arguments", "run"]


def _publisher_main(args: argparse.Namespace) -> int:
    """``--role publisher``: run :class:`SimTraffic` and print a JSON line with the counts."""
    from pickbus.bus.config import BusConfig
    from pickbus.bus.node import Node

    speed = 0.0 if str(args.speed) == "max" else float(args.speed)
    cfg = BusConfig.from_env(cell=args.cell, connect=args.router)
    with Node("simtraffic", cfg, clock=False) as node:
        traffic = SimTraffic(node, speed=speed, noise=args.noise)
        signal.signal(signal.SIGTERM, lambda *_: traffic.stop.set())
        time.sleep(args.settle)
        counts = traffic.run(args.session_s)
        time.sleep(0.2)
    print(json.dumps({"counts": counts, "bytes": traffic.bytes, "elapsed_s": traffic.elapsed_s}), flush=True)
    return 0


# ---------------------------------------------------------------------------------------------
# bench phases
# ---------------------------------------------------------------------------------------------
def _pct(values: list[float], p: float) -> float:
    return float(np.percentile(np.asarray(values), p)) if values else float("nan")


def _cli(*argv: str) -> list[str]:
    return [*CLI, *argv]


def _wait_for(path: Path, needle: str, timeout_s: float, proc: subprocess.Popen[bytes] | None = None) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            if needle in path.read_text(errors="replace"):
                return True
        except OSError:
            pass
        if proc is not None and proc.poll() is not None:
            return False
        time.sleep(0.05)
    return False


class _Procs:
    """Child processes of the bench, stopped (SIGTERM, then SIGKILL) at exit."""

    def __init__(self, tmp: Path, env: dict[str, str]) -> None:
        self.tmp = tmp
        self.env = env
        self.procs: list[subprocess.Popen[bytes]] = []

    def start(self, name: str, argv: list[str]) -> tuple[subprocess.Popen[bytes], Path]:
        log = self.tmp / f"{name}.log"
        out = open(log, "ab")
        p = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=self.env)
        self.procs.append(p)
        return p, log

    @staticmethod
    def stop(p: subprocess.Popen[bytes], timeout_s: float = 60.0) -> int:
        return terminate(p, timeout_s)

    def close(self) -> None:
        for p in reversed(self.procs):
            self.stop(p, 10.0)


def _file_counts(path: Path) -> tuple[dict[str, int], dict[str, dict[str, str]]]:
    """Messages per topic (from the summary) and the metadata records of a recording."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s is not None and s.statistics is not None
        counts: dict[str, int] = {}
        for cid, n in s.statistics.channel_message_counts.items():
            t = s.channels[cid].topic
            counts[t] = counts.get(t, 0) + n
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
    return counts, meta


def _record(procs: _Procs, out: Path, cell: str, name: str, extra: list[str] = ()) -> tuple[subprocess.Popen[bytes], Path]:  # type: ignore[assignment]
    p, log = procs.start(name, _cli("record", "--cell", cell, "-o", str(out), "--log-format", "json",
                                     *extra))
    if not _wait_for(log, '"msg": "recording"', 20.0, p):
        raise RuntimeError(f"recorder did not start: {log.read_text(errors='replace')[-2000:]}")
    time.sleep(0.3)
    return p, log


def phase_writer(tmp: Path, seconds: float, frames: list[bytes]) -> dict[str, float]:
    """The recorder's writer path in-process, fed as fast as it drains."""
    from pickbus.v1 import camera_pb2, robot_pb2

    from services.recorder.options import RecorderOptions
    from services.recorder.recorder import Recorder
    from services.recorder.recv_clock import RecvClock

    rec = Recorder(RecorderOptions(output=tmp / "writer.mcap", cell="bench", block_s=3600.0,
                                   queue_bytes=256 * 1024 * 1024), RecvClock("wall"))
    rec.start()
    img = camera_pb2.CameraImage(encoding=camera_pb2.CameraImage.RGB8, width=W, height=H, step=W * 3)
    img.intrinsics.fx = img.intrinsics.fy = 600.0
    js = robot_pb2.JointState(position=[0.1] * 7, velocity=[0.0] * 7, effort_ext=[0.0] * 7, position_cmd=[0.1] * 7,
                              name=[f"panda_joint{i}" for i in range(1, 8)])
    enc_img = "application/protobuf;pickbus.v1.CameraImage"
    enc_js = "application/protobuf;pickbus.v1.JointState"
    nbytes = nmsgs = 0
    seq = {k: 0 for k in ("ri", "bi", "rj", "bj")}
    t_end = time.perf_counter() + seconds
    t0 = time.perf_counter()
    i = 0
    while time.perf_counter() < t_end:
        # per 1/30 s: one image per camera, 2 x 16.7 joint states (1 kHz in total)
        for arm, k in (("red", "ri"), ("blue", "bi")):
            seq[k] += 1
            img.header.seq = seq[k]
            img.header.stamp_ns = time.time_ns()
            img.data = frames[i % len(frames)]
            data = img.SerializeToString()
            rec.queue.put((keys.CAMERA_IMAGE.expr("bench", arm=arm), enc_img, time.time_ns(), data, False),
                          len(data), 3600.0)
            nbytes += len(data)
            nmsgs += 1
        for _ in range(17):
            for arm, k in (("red", "rj"), ("blue", "bj")):
                seq[k] += 1
                js.header.seq = seq[k]
                js.header.stamp_ns = time.time_ns()
                data = js.SerializeToString()
                rec.queue.put((keys.JOINT_STATE.expr("bench", arm=arm), enc_js, time.time_ns(), data, False),
                              len(data), 3600.0)
                nbytes += len(data)
                nmsgs += 1
        i += 1
    while len(rec.queue):
        time.sleep(0.01)
    stats = rec.close()
    dt = time.perf_counter() - t0
    return {"writer_throughput_mb_s": nbytes / dt / 1e6, "writer_throughput_msgs_s": nmsgs / dt,
            "writer_dropped": float(stats["dropped"]), "writer_derived_dropped": float(stats.get("derived_dropped", 0))}


def phase_session(procs: _Procs, tmp: Path, name: str, cell: str, router: str, session_s: float, speed: str,
                  noise: int, record_extra: list[str]) -> dict[str, Any]:
    """Record a session of the generator; compare published and recorded counts."""
    out = tmp / f"{name}.mcap"
    rec, rec_log = _record(procs, out, cell, f"record-{name}", record_extra)
    pub = MatchRunner(procs.env, timeout_s=session_s * 20 + 120).run(
        ["bench", "recorder", "--role", "publisher", "--cell", cell, "--router", router, "--session-s",
         str(session_s), "--speed", speed, "--noise", str(noise), "--settle", "0.3"])
    (tmp / f"publisher-{name}.log").write_text(pub.stderr)
    wall = pub.wall_s
    pub_res = pub.json()
    time.sleep(1.0)
    rc = procs.stop(rec, 120.0)
    counts, meta = _file_counts(out)
    from pickbus.mcap.inspect import summarize

    info = summarize(out)
    bus_ch = [c for c in info["channels"] if not c["derived"] and c["first_ns"] is not None]
    span_s = (max(c["last_ns"] for c in bus_ch) - min(c["first_ns"] for c in bus_ch)) / 1e9 if bus_ch else 0.0
    published = pub_res["counts"]
    lost = sum(max(0, n - counts.get(k, 0)) for k, n in published.items())
    st = meta.get("recorder_stats", {})
    gaps = int(meta.get("sequence_gaps", {}).get("_total_gaps", "0"))
    return {"file": out, "rc": rc, "published": sum(published.values()), "published_by_key": published,
            "recorded": sum(counts.get(k, 0) for k in published), "lost": lost,
            "dropped": int(st.get("dropped", "0")), "gaps": gaps, "size": out.stat().st_size,
            "pub_bytes": pub_res["bytes"], "pub_elapsed_s": pub_res["elapsed_s"], "wall_s": wall,
            "derived_dropped": int(st.get("derived_dropped", "0")), "queue_peak": int(st.get("queue_peak_bytes", "0")),
            "recv_span_s": span_s,
            "write_span_s": (int(st.get("last_write_wall_ns", "0")) - int(st.get("first_recv_wall_ns", "0"))) / 1e9}


def phase_playback(procs: _Procs, file: Path, play_cell: str, router: str, start_s: float, play_s: float,
                   extra: tuple[str, ...] = ()) -> dict[str, Any]:
    """Replay a slice at rate 1 into ``play_cell``; intervals here vs in the file."""
    import zenoh
    from mcap.reader import make_reader

    from pickbus.bus.config import BusConfig
    from pickbus.bus.node import Node

    from pickbus.bus.wire import load_types, read_header

    load_types()
    rx: list[tuple[str, int, int]] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        t = time.perf_counter_ns()
        seq, _ = read_header(sample.payload.to_bytes())
        with lock:
            rx.append((str(sample.key_expr), seq, t))

    with Node("bench-rx", BusConfig(cell=play_cell, connect=(router,)), clock=False) as node:
        sub = node.session.declare_subscriber(keys.cell_keys(play_cell), on)
        time.sleep(0.3)
        p, log = procs.start("play", _cli("play", str(file), "--cell", play_cell, "--rate", "1", "--clock", "--start",
                                          str(start_s), "--end", str(start_s + play_s), "--no-progress",
                                          "--latch-period", "0", "--log-format", "json", *extra))
        p.wait(play_s * 4 + 60)
        time.sleep(0.5)
        sub.undeclare()
    # recorded log times of the same slice, in log order
    with open(file, "rb") as f:
        r = make_reader(f)
        s = r.get_summary()
        assert s is not None and s.statistics is not None
        t0 = s.statistics.message_start_time
        lo, hi = t0 + int(start_s * 1e9), t0 + int((start_s + play_s) * 1e9)
        recorded: dict[tuple[str, int], int] = {}
        for _schema, ch, m in r.iter_messages(starting_at=lo, ending_at=hi):
            if ch.metadata.get("derived") == "true":
                continue
            rel = keys.in_cell(ch.topic, play_cell)
            recorded[(rel, m.sequence)] = m.log_time
    pairs = []
    for key, seq, t in rx:
        rel = key
        lt = recorded.get((rel, seq & 0xFFFFFFFF))
        if lt is not None:
            pairs.append((lt, t))
    pairs.sort()
    errs = []
    for (l0, r0), (l1, r1) in zip(pairs, pairs[1:]):
        errs.append(abs((r1 - r0) - (l1 - l0)) / 1e6)
    return {"rc": p.returncode, "received": len(rx), "matched": len(pairs), "expected": len(recorded),
            "err_p50_ms": _pct(errs, 50), "err_p99_ms": _pct(errs, 99), "err_max_ms": max(errs) if errs else float("nan")}


# ---------------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------------
def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print a JSON object as the last stdout line")
    parser.add_argument("--session-s", type=float, default=60.0, help="sim seconds of the full-rate session")
    parser.add_argument("--speed", default="1", help="sim seconds per wall second in the session ('max' = unpaced)")
    parser.add_argument("--bus-s", type=float, default=10.0, help="sim seconds of the unpaced throughput phase")
    parser.add_argument("--writer-s", type=float, default=6.0, help="seconds of the in-process writer phase")
    parser.add_argument("--play-s", type=float, default=10.0, help="seconds of the session replayed for timing")
    parser.add_argument("--noise", type=int, default=2, help="image sensor noise amplitude (0 = flattering)")
    parser.add_argument("--no-realtime", action="store_true", help="skip the second playback with --realtime")
    parser.add_argument("--keep", action="store_true", help="keep the recordings and logs (printed path)")
    parser.add_argument("--tmp", default=None, help="folder for recordings (default: a new temp folder)")
    parser.add_argument("--skip", nargs="*", default=[], choices=("writer", "bus", "session", "playback"))
    # the traffic-generator role (used by the bench itself)
    parser.add_argument("--role", default="bench", choices=("bench", "publisher"), help=argparse.SUPPRESS)
    parser.add_argument("--cell", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--router", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--settle", type=float, default=0.3, help=argparse.SUPPRESS)


def run(args: argparse.Namespace) -> int:
    if args.role == "publisher":
        return _publisher_main(args)
    from pickbus.bus.config import free_port

    tmp = Path(args.tmp) if args.tmp else Path(tempfile.mkdtemp(prefix="pickbus-bench-recorder-"))
    tmp.mkdir(parents=True, exist_ok=True)
    router = f"tcp/127.0.0.1:{free_port()}"
    env = dict(os.environ)
    env.update({"PICKBUS_ROUTER": router, "PICKBUS_LOG_FORMAT": "json"})
    procs = _Procs(tmp, env)
    res: dict[str, Any] = {"cores": os.cpu_count(), "image": f"{W}x{H} RGB8", "noise": args.noise}
    t_start = time.monotonic()
    ok = True
    try:
        rp, rlog = procs.start("router", _cli("router", "--listen", router))
        time.sleep(0.7)
        frames = make_frames(8, noise=args.noise)
        if "writer" not in args.skip:
            w = phase_writer(tmp, args.writer_s, frames)
            res.update({k: round(v, 2) for k, v in w.items()})
            print(f"writer (in-process): {w['writer_throughput_mb_s']:.1f} MB/s, "
                  f"{w['writer_throughput_msgs_s']:.0f} msg/s, dropped {w['writer_dropped']:.0f}")
        if "bus" not in args.skip:
            b = phase_session(procs, tmp, "bus", "benchbus", router, args.bus_s, "max", args.noise, [])
            span = max(1e-3, b["write_span_s"])  # first sample received -> last one written
            mb_s = b["pub_bytes"] / span / 1e6
            res.update({"throughput_mb_s": round(mb_s, 1), "throughput_msgs_s": round(b["published"] / span, 0),
                        "throughput_lost": b["lost"], "throughput_dropped": b["dropped"],
                        "throughput_x_realtime": round(args.bus_s / span, 2),
                        "throughput_queue_peak_mb": round(b["queue_peak"] / 1e6, 1)})
            print(f"bus end-to-end (unpaced publisher -> router -> recorder -> file, {args.bus_s:g} s of traffic "
                  f"written in {span:.2f} s): {mb_s:.1f} MB/s, {res['throughput_msgs_s']:.0f} msg/s, "
                  f"{res['throughput_x_realtime']}x real time, lost {b['lost']}, dropped {b['dropped']}, "
                  f"queue peak {res['throughput_queue_peak_mb']} MB")
            ok &= b["lost"] == 0
            if not args.keep:
                b["file"].unlink(missing_ok=True)
        if "session" not in args.skip:
            s = phase_session(procs, tmp, "session", "benchsess", router, args.session_s, args.speed, args.noise, [])
            minutes = args.session_s / 60.0
            res.update({"session_s": args.session_s, "session_speed": args.speed,
                        "session_wall_s": round(s["wall_s"], 1), "session_messages": s["published"],
                        "session_recorded": s["recorded"], "lost_messages": s["lost"],
                        "dropped_messages": s["dropped"], "sequence_gaps": s["gaps"],
                        "derived_dropped": s["derived_dropped"],
                        "queue_peak_mb": round(s["queue_peak"] / 1e6, 1),
                        "file_mb": round(s["size"] / 1e6, 1), "file_mb_per_min": round(s["size"] / 1e6 / minutes, 1),
                        "payload_mb_per_min": round(s["pub_bytes"] / 1e6 / minutes, 1),
                        "compression_ratio": round(s["pub_bytes"] / max(1, s["size"]), 2)})
            print(f"session: {args.session_s:g} s sim at speed {args.speed} ({s['wall_s']:.1f} s wall), "
                  f"{s['published']} published, {s['recorded']} recorded, lost {s['lost']}, dropped {s['dropped']}, "
                  f"gaps {s['gaps']}, file {res['file_mb']} MB ({res['file_mb_per_min']} MB/min, "
                  f"ratio {res['compression_ratio']})")
            ok &= s["lost"] == 0
            if "playback" not in args.skip:
                start = min(2.0, args.session_s / 4)
                play_s = min(args.play_s, max(1.0, args.session_s - start - 0.5))
                pb = phase_playback(procs, s["file"], "benchplay", router, start, play_s)
                res.update({"timing_err_p50_ms": round(pb["err_p50_ms"], 3), "timing_err_p99_ms": round(pb["err_p99_ms"], 3),
                            "timing_err_max_ms": round(pb["err_max_ms"], 3), "playback_s": play_s,
                            "playback_messages": pb["matched"], "playback_expected": pb["expected"]})
                print(f"playback at rate 1 ({play_s:g} s, {pb['matched']}/{pb['expected']} messages): interval error "
                      f"p50 {pb['err_p50_ms']:.3f} ms, p99 {pb['err_p99_ms']:.3f} ms, max {pb['err_max_ms']:.2f} ms")
                if not args.no_realtime:
                    rt = phase_playback(procs, s["file"], "benchplayrt", router, start, play_s, ("--realtime",))
                    res.update({"timing_err_p50_ms_realtime": round(rt["err_p50_ms"], 3),
                                "timing_err_p99_ms_realtime": round(rt["err_p99_ms"], 3),
                                "timing_err_max_ms_realtime": round(rt["err_max_ms"], 3)})
                    print(f"playback at rate 1 with --realtime: interval error p50 {rt['err_p50_ms']:.3f} ms, "
                          f"p99 {rt['err_p99_ms']:.3f} ms, max {rt['err_max_ms']:.2f} ms")
            if not args.keep:
                s["file"].unlink(missing_ok=True)
    finally:
        procs.close()
    res["bench_wall_s"] = round(time.monotonic() - t_start, 1)
    res["ok"] = bool(ok)
    if args.keep:
        print(f"kept: {tmp}")
    elif args.tmp:
        for f in tmp.glob("*.mcap"):
            f.unlink(missing_ok=True)
    else:
        import shutil

        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(res))
    return 0 if ok else 1
