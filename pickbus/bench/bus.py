"""``pickbus bench bus``: round-trip latency of a small typed message between two processes through
the embedded router, next to raw zenoh-python bytes on the same path in the same run, and image
throughput (800x448 RGB8 CameraImage frames per second, decoded by the receiver).

Three processes: a router, an echo responder, and this one. Typed and raw pings alternate in
batches so both see the same machine load. JSON keys: rtt_p50_us, rtt_p99_us, raw_rtt_p50_us,
raw_rtt_p99_us, overhead_ratio (rtt_p50_us / raw_rtt_p50_us), image_fps, image_mb_s.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time
from typing import Any, Callable

import numpy as np
import zenoh

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.v1 import camera_pb2, common_pb2, robot_pb2

HELP = "Bus round-trip latency (typed vs raw zenoh, same run) and image throughput."

W, H = 800, 448


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print a JSON object as the last line")
    parser.add_argument("--pings", type=int, default=2000, help="round trips per variant (default %(default)s)")
    parser.add_argument("--frames", type=int, default=150, help="image frames (default %(default)s)")
    parser.add_argument("--responder", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--router", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--cell", default="bench", help=argparse.SUPPRESS)


# Rows of the key table, in a cell of the bench's own: typed pings go out as red's joint state and
# come back as blue's, raw pings on the joint-target keys, images as red's camera, done as the clock.
PING, PONG = (keys.JOINT_STATE, "red"), (keys.JOINT_STATE, "blue")
IMAGE, IMAGE_DONE = (keys.CAMERA_IMAGE, "red"), keys.CLOCK


def _raw_keys(cell: str) -> tuple[str, str]:
    """(raw ping, raw pong) key expressions."""
    return keys.JOINT_TARGET.expr(cell, arm="red"), keys.JOINT_TARGET.expr(cell, arm="blue")


def _responder(args: argparse.Namespace) -> int:
    """Echo typed pings (decode, re-encode), echo raw bytes, count decoded images."""
    cfg = BusConfig(cell=args.cell, connect=(args.router,))
    rping_key, rpong_key = _raw_keys(args.cell)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Node("bench-responder", cfg, clock=False) as node:
        pong = node.publisher(PONG[0], robot_pb2.JointState, arm=PONG[1])
        node.subscribe(PING[0], robot_pb2.JointState, lambda m: None if pong.put(m) else None, arm=PING[1])
        rpong = node.session.declare_publisher(rpong_key)
        node.session.declare_subscriber(rping_key, lambda s: rpong.put(s.payload))
        done = node.publisher(IMAGE_DONE, common_pb2.Clock)
        state = {"n": 0, "t0": 0.0}

        def on_img(m: camera_pb2.CameraImage) -> None:
            if state["n"] == 0:
                state["t0"] = time.perf_counter()
            state["n"] += 1
            arr = np.frombuffer(m.data, dtype=np.uint8)
            if arr.size != m.width * m.height * 3:
                return
            if state["n"] == int(m.header.frame_id or "0"):
                el = time.perf_counter() - state["t0"]
                done.put(common_pb2.Clock(sim_time_ns=int(el * 1e9), real_time_factor=float(state["n"])))

        node.subscribe(IMAGE[0], camera_pb2.CameraImage, on_img, arm=IMAGE[1], queue_size=4)
        print("ready", flush=True)
        stop.wait()
    return 0


def _pct(a: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(a), q))


def _measure(args: argparse.Namespace, router: str) -> dict[str, float]:
    cfg = BusConfig(cell=args.cell, connect=(router,))
    rping_key, rpong_key = _raw_keys(args.cell)
    with Node("bench-client", cfg, clock=False) as node:
        typed_rx = threading.Event()
        raw_rx = threading.Event()
        node.subscribe(PONG[0], robot_pb2.JointState, lambda m: typed_rx.set(), arm=PONG[1])
        node.session.declare_subscriber(rpong_key, lambda s: raw_rx.set())
        ping = node.publisher(PING[0], robot_pb2.JointState, arm=PING[1])
        rping = node.session.declare_publisher(rping_key)
        msg = robot_pb2.JointState(position=[0.1] * 7, velocity=[0.0] * 7)
        raw = msg.SerializeToString() + b"\0" * 24  # same size as the typed message with its header
        time.sleep(0.5)
        typed: list[float] = []
        rawl: list[float] = []

        def one(rx: threading.Event, send: Callable[[], object], what: str) -> float:
            rx.clear()
            t0 = time.perf_counter()
            send()
            if not rx.wait(2.0):
                raise TimeoutError(f"{what} ping lost")
            return time.perf_counter() - t0

        def one_typed() -> float:
            return one(typed_rx, lambda: ping.put(msg), "typed")

        def one_raw() -> float:
            return one(raw_rx, lambda: rping.put(raw), "raw")

        for _ in range(50):  # warm-up
            one_typed()
            one_raw()
        batch = 50
        for _ in range(max(1, args.pings // batch)):
            typed += [one_typed() for _ in range(batch)]
            rawl += [one_raw() for _ in range(batch)]

        # image throughput: publish frames as fast as the bus takes them (BLOCK congestion control)
        done = node.subscribe(IMAGE_DONE, common_pb2.Clock)
        img_pub = node.publisher(IMAGE[0], camera_pb2.CameraImage, arm=IMAGE[1])
        frame = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8).tobytes()
        n = args.frames
        for i in range(n):
            img_pub.put(camera_pb2.CameraImage(encoding=camera_pb2.CameraImage.RGB8, width=W, height=H,
                                               step=W * 3, data=frame), frame_id=str(n))
        res = done.recv(timeout_s=60.0)
        elapsed = res.sim_time_ns * 1e-9
        fps = (n - 1) / elapsed if elapsed > 0 else float("nan")
    us = 1e6
    return {
        "rtt_p50_us": _pct(typed, 50) * us,
        "rtt_p99_us": _pct(typed, 99) * us,
        "raw_rtt_p50_us": _pct(rawl, 50) * us,
        "raw_rtt_p99_us": _pct(rawl, 99) * us,
        "overhead_ratio": _pct(typed, 50) / _pct(rawl, 50),
        "image_fps": fps,
        "image_mb_s": fps * W * H * 3 / 1e6,
        "pings": float(len(typed)),
        "frames": float(n),
    }


def run(args: argparse.Namespace) -> int:
    if args.responder:
        return _responder(args)
    router = f"tcp/127.0.0.1:{free_port()}"
    env = dict(os.environ, PICKBUS_LOG_LEVEL="warning")
    procs: list[subprocess.Popen[Any]] = [subprocess.Popen([sys.executable, "-m", "pickbus.cli.main", "router", "--listen", router], env=env)]
    try:
        time.sleep(0.5)
        resp = subprocess.Popen([sys.executable, "-m", "pickbus.cli.main", "bench", "bus", "--responder",
                                 "--router", router, "--cell", args.cell], env=env, stdout=subprocess.PIPE, text=True)
        procs.append(resp)
        if resp.stdout is None or resp.stdout.readline().strip() != "ready":
            print("responder failed to start", file=sys.stderr)
            return 1
        out = _measure(args, router)
    finally:
        for p in reversed(procs):
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                p.kill()
    print(f"typed rtt p50 {out['rtt_p50_us']:.0f} us  p99 {out['rtt_p99_us']:.0f} us")
    print(f"raw   rtt p50 {out['raw_rtt_p50_us']:.0f} us  p99 {out['raw_rtt_p99_us']:.0f} us")
    print(f"overhead ratio (typed p50 / raw p50) {out['overhead_ratio']:.2f}")
    print(f"image throughput {out['image_fps']:.1f} frames/s ({out['image_mb_s']:.0f} MB/s) at {W}x{H} RGB8")
    if args.json:
        print(json.dumps({k: round(v, 3) for k, v in out.items()}))
    return 0
