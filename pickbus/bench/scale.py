"""``pickbus bench scale``: 1, 2 and 4 cells of full-rate sensor traffic through one router and
through two meshed routers; the control round trip under that load, image delivery, router CPU.

What a cell is (``--cell``, JSON ``cell_kind``):

- ``synthetic`` (default): one light process per cell ``scale<i>``
  (:class:`pickbus.testing.synthetic_cell.SyntheticCell`): both arms behind the REAL bridge
  :class:`~bridge.arm_channel.ArmChannel` (inbox, intake thread, limits and lease checks,
  ``command_result`` on the bus, the ruckig tracker) on kinematic robots (the joints are where the
  reference is; no physics), joint state of both arms at 500 Hz, gripper and motion state at 50 Hz,
  status at 1 Hz, and both arms' 800x448 RGB8 images at ``--camera-hz`` (30 Hz).
- ``sim``: a real ``pickbus sim --no-camera --teams red,blue --speed 1`` (MuJoCo, both arms at
  500 Hz) plus a camera process publishing both arms' images, per cell. Heavy: on a 2-core machine
  four sims and four camera processes saturate the CPU, and the tail measures that.

On the other side of the bus, a consumer process subscribes every cell's images and joint states
(as perception and the strategy would) and this process is the controller: for every arm of every
cell, joint targets at ``--rate`` Hz (each arm's controller in its own slot of the period, as
independent strategies are, not all in one burst), each timed from the put to its
``command_result`` (the arm channel's accept after its limits check).

Topologies: ``one_router`` (every process on one router) and ``two_routers`` (cells on router A,
the robot host; consumer and controller on router B, the compute host; the routers meshed with
``--peers``, so every image and every command crosses both). For each of 1, 2, 4 cells
(``--counts``), after a warm-up, one window of ``--measure-s`` wall seconds gives: control round
trip p50 / p99 (ms), the return leg alone (the result's header ``wall_ns``, stamped at the cell's
put, to its arrival: bus and router), images published per second (from the images' header
sequence numbers) and delivered per second, joint states delivered per second, router CPU (both
routers in the mesh) and the cells' own CPU per cell, in % of one core, from ``/proc/<pid>/stat``.
JSON keys: ``cell_kind``, ``cells`` (the rows), ``rtt_p99_ratio_4_vs_1`` (one router),
``rtt_p99_ratio_4_vs_1_two_routers``, ``return_leg_p99_ratio_4_vs_1``, ``goal_met`` (every
measured ratio <= 2), ``load_average``. Timings on a shared machine depend on its load: say it.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
import numpy.typing as npt

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.bus.wire import read_header
from pickbus.testing.procs import Proc, start_proc
from pickbus.testing.synthetic_cell import SyntheticCell
from pickbus.testing.traffic import H, W, make_frames
from pickbus.v1 import camera_pb2, robot_pb2
from pickbus.world.config import load_world

HELP = "Control round trip, image delivery and router CPU for 1, 2, 4 cells through one and two meshed routers."

CLI = [sys.executable, "-m", "pickbus.cli.main"]
ARMS = ("red", "blue")
CELL_COUNTS = (1, 2, 4)
_RESULT = "RESULT "
#: ``--cell`` kinds: what one cell of the bench is
CELL_KINDS = {
    "synthetic": "one light process per cell: both arms behind the real bridge arm channel (limits checks, "
                 "command_result) on kinematic robots, joint state 500 Hz, two 800x448 RGB8 cameras 30 Hz",
    "sim": "a real MuJoCo 'pickbus sim --no-camera --teams red,blue --speed 1' plus a camera process "
           "(physics of both arms at 500 Hz: heavy, on a small machine the sims' CPU dominates)",
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print a JSON object as the last line")
    parser.add_argument("--measure-s", type=float, default=12.0, help="measured window per configuration (wall s)")
    parser.add_argument("--warmup-s", type=float, default=2.0, help="warm-up before each window (wall s)")
    parser.add_argument("--rate", type=float, default=25.0, help="joint targets per arm and second")
    parser.add_argument("--camera-hz", type=float, default=30.0, help="images per camera and second")
    parser.add_argument("--topologies", default="one_router,two_routers", help="comma-separated")
    parser.add_argument("--counts", default=",".join(map(str, CELL_COUNTS)),
                        help="comma-separated cell counts, growing (default %(default)s; the ratio needs 1 and 4)")
    parser.add_argument("--cell", choices=tuple(CELL_KINDS), default="synthetic",
                        help="what a cell is: " + "; ".join(f"{k}: {v}" for k, v in CELL_KINDS.items()))
    parser.add_argument("--role", choices=("cell", "camera", "consumer"), default=None, help=argparse.SUPPRESS)
    parser.add_argument("--router", default=None, help=argparse.SUPPRESS)
    parser.add_argument("--cell-name", default="scale0", help=argparse.SUPPRESS)


# ------------------------------------------------------------------------------------- helper roles
def _cell(args: argparse.Namespace) -> int:
    """One synthetic cell (:class:`pickbus.testing.synthetic_cell.SyntheticCell`) until SIGTERM."""
    cell: list[SyntheticCell] = []
    signal.signal(signal.SIGTERM, lambda *_: cell[0].stop.set() if cell else sys.exit(0))
    with Node(f"bridge-{args.cell_name}", BusConfig(cell=args.cell_name, connect=(args.router,)), clock=False) as node:
        cell.append(SyntheticCell(node, ARMS, args.camera_hz))
        cell[0].run()
        print(f"steps {cell[0].steps} skipped {cell[0].steps_skipped} images {cell[0].images}", flush=True)
    return 0


def _camera(args: argparse.Namespace) -> int:
    """Publish both arms' camera images of one cell at ``--camera-hz`` (sequence in the header; frames
    that are late by more than a period are skipped, never sent in a burst)."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    frames = make_frames(4)
    with Node(f"camera-{args.cell_name}", BusConfig(cell=args.cell_name, connect=(args.router,)),
              clock=False) as node:
        pubs = {arm: node.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm=arm) for arm in ARMS}
        period = 1.0 / args.camera_hz
        t_next, k = time.monotonic(), 0
        while not stop.is_set():
            for arm, pub in pubs.items():
                msg = camera_pb2.CameraImage(width=W, height=H, step=W * 3, encoding=camera_pb2.CameraImage.RGB8,
                                             data=frames[k % len(frames)])
                pub.put(msg, frame_id=f"{arm}/camera")
            k += 1
            t_next += period
            if t_next < time.monotonic() - period:  # fell behind (a starved process): drop frames, as a
                t_next = time.monotonic()            # camera does, instead of bursting to catch up
            stop.wait(max(0.0, t_next - time.monotonic()))
    return 0


def _consumer(args: argparse.Namespace) -> int:
    """Subscribe every ``scale<i>`` cell's images and joint states; at SIGTERM print what arrived when:
    images as (wall s, key, header seq), joint states as counts per cell and tenth of a second."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    images: list[tuple[float, str, int]] = []
    joints: dict[str, dict[int, int]] = {}
    lock = threading.Lock()

    def on_image(sample: Any) -> None:
        key = str(sample.key_expr)
        if not key.startswith("pickbus/scale"):
            return
        seq, _ = read_header(sample.payload.to_bytes())
        with lock:
            images.append((time.time(), key, seq))

    arrivals: dict[str, list[float]] = {}

    def on_joint_of(cell: str) -> Callable[[Any], None]:
        times = arrivals.setdefault(cell, [])
        now = time.time

        def on_joint(_sample: Any) -> None:  # one append per sample: the count is all we need
            times.append(now())

        return on_joint

    cells = [f"scale{i}" for i in range(max(int(c) for c in args.counts.split(",") if c.strip()))]
    with Node("scale-consumer", BusConfig(cell="scale0", connect=(args.router,)), clock=False) as node:
        subs = [node.session.declare_subscriber(keys.CAMERA_IMAGE.template.format(cell="*", arm="*"), on_image)]
        subs += [node.session.declare_subscriber(keys.JOINT_STATE.template.format(cell=c, arm="*"), on_joint_of(c))
                 for c in cells]
        print("ready", flush=True)
        stop.wait()
        for s in subs:
            s.undeclare()
    for cell, times in arrivals.items():
        per = joints.setdefault(cell, {})
        for t in times:
            b = int(t * 10)
            per[b] = per.get(b, 0) + 1
    with lock:
        print(_RESULT + json.dumps({"images": images, "joints": joints}), flush=True)
    return 0


# ------------------------------------------------------------------------------------- measurement
def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of a process so far (``/proc/<pid>/stat``)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Controller:
    """Joint targets to every arm of one cell, alternating between two poses; round trips timed."""

    def __init__(self, router: str, cell: str) -> None:
        self.node = Node(f"scale-control-{cell}", BusConfig(cell=cell, connect=(router,)), clock=False)
        q0 = np.asarray(load_world().panda.neutral, dtype=float)
        self.poses = [q0, q0 + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])]
        self.pubs = {arm: self.node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=arm) for arm in ARMS}
        self.sent: dict[int, float] = {}
        self.rtts: list[tuple[float, float, float]] = []  # (wall s at the answer, round trip s, return leg s)
        self._lock = threading.Lock()
        self.node.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, self._on_result, arm="*")
        self._id = 0
        self._js: Any = self.node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, arm="red", queue_size=1)

    def _on_result(self, res: robot_pb2.CommandResult) -> None:
        t, wall_ns = time.perf_counter(), time.time_ns()
        back = (wall_ns - res.header.wall_ns) * 1e-9  # the sim's put to here: the bus alone (one clock)
        with self._lock:
            t0 = self.sent.pop(res.command_id, None)
            if t0 is not None and res.accepted:
                self.rtts.append((wall_ns * 1e-9, t - t0, back))

    def reset(self) -> None:
        with self._lock:
            self.rtts.clear()
            self.sent.clear()

    def unanswered(self, older_than_s: float = 1.0) -> int:
        """Targets sent more than ``older_than_s`` ago that got no accepted result."""
        t = time.perf_counter() - older_than_s
        with self._lock:
            return sum(1 for t0 in self.sent.values() if t0 < t)

    def ready(self, timeout_s: float) -> bool:
        """The cell publishes joint states (it is up). Then the joint-state subscription is undeclared:
        the controller's process decodes only command results (the consumer takes the sensor load)."""
        if self._js is None:
            return True
        try:
            self._js.wait_latest(timeout_s)
        except Exception:
            return False
        self._js.undeclare()
        self._js = None
        return True

    def send(self, arm: str) -> None:
        """One joint target to ``arm`` (the two poses alternate every second target of the cell)."""
        self._id += 1
        msg = robot_pb2.JointTarget(command_id=self._id, position=self.poses[self._id // 2 % 2].tolist(),
                                    velocity_scale=0.3)
        with self._lock:
            self.sent[self._id] = time.perf_counter()
        self.pubs[arm].put(msg)

    def close(self) -> None:
        self.node.close()


class _Topology:
    """The routers of one topology and the cells started on them."""

    def __init__(self, name: str, env: dict[str, str], counts: str) -> None:
        self.name, self.env, self.counts = name, env, counts
        self.robot = f"tcp/127.0.0.1:{free_port()}"
        self.compute = self.robot if name == "one_router" else f"tcp/127.0.0.1:{free_port()}"
        self.routers: list[Proc] = []
        self.cells: list[list[Proc]] = []  # per cell, its processes
        self.controllers: list[_Controller] = []
        self.consumer: Proc | None = None
        eps = [self.robot] if self.robot == self.compute else [self.robot, self.compute]
        for i, ep in enumerate(eps):
            peers = [e for e in eps if e != ep]
            self.routers.append(start_proc(f"router{i}", [*CLI, "router", "--listen", ep, "--peers", ",".join(peers),
                                                          "--name", f"router-{i}", "--cell", "scale0"], env))
        time.sleep(1.0)

    def start_consumer(self) -> None:
        self.consumer = start_proc("scale-consumer", [*CLI, "bench", "scale", "--role", "consumer",
                                                      "--router", self.compute, "--counts", self.counts], self.env)
        deadline = time.monotonic() + 30.0
        while "ready" not in self.consumer.log() and time.monotonic() < deadline:
            time.sleep(0.1)

    def grow(self, n: int, camera_hz: float, kind: str) -> None:
        while len(self.cells) < n:
            cell = f"scale{len(self.cells)}"
            env = dict(self.env, PICKBUS_ROUTER=self.robot, PICKBUS_CELL=cell)
            role = [*CLI, "bench", "scale", "--router", self.robot, "--cell-name", cell, "--camera-hz", str(camera_hz)]
            if kind == "sim":
                self.cells.append([
                    start_proc(f"sim-{cell}", [*CLI, "sim", "--no-camera", "--teams", ",".join(ARMS), "--speed", "1"],
                               env),
                    start_proc(f"camera-{cell}", [*role, "--role", "camera"], env)])
            else:
                self.cells.append([start_proc(f"cell-{cell}", [*role, "--role", "cell"], env)])
            self.controllers.append(_Controller(self.compute, cell))
        for c in self.controllers:
            if not c.ready(120.0):
                raise RuntimeError(f"a sim of {self.name} did not come up")

    def router_cpu_s(self) -> float:
        return sum(_cpu_s(r.popen.pid) for r in self.routers)

    def cells_cpu_s(self, n: int) -> float:
        """CPU seconds so far of the first ``n`` cells' processes."""
        return sum(_cpu_s(p.popen.pid) for procs in self.cells[:n] for p in procs)

    def stop_consumer(self) -> dict[str, Any]:
        assert self.consumer is not None
        self.consumer.stop(20.0)
        line = next((ln for ln in self.consumer.log().splitlines() if ln.startswith(_RESULT)), None)
        return json.loads(line[len(_RESULT):]) if line else {"images": [], "joints": {}}

    def close(self) -> None:
        for c in self.controllers:
            c.close()
        for procs in self.cells:
            for p in reversed(procs):
                p.stop()
        if self.consumer is not None and self.consumer.alive():
            self.consumer.stop()
        for r in self.routers:
            r.stop()


def _window(topo: _Topology, n: int, args: argparse.Namespace) -> dict[str, Any]:
    """Send targets through warm-up and window; returns the window's bounds, CPU and round trips."""
    # every arm of every cell has its own controller, none in step with another: the period is cut
    # into one slot per arm, so the targets of different arms and cells do not leave in one burst
    slots = [(c, arm) for c in topo.controllers[:n] for arm in ARMS]
    period = 1.0 / args.rate / len(slots)
    t_end_warm = time.monotonic() + args.warmup_s
    for c in topo.controllers[:n]:
        c.reset()
    t0 = cpu0 = ccpu0 = 0.0
    t_next = time.monotonic()
    measuring = False
    t_stop = float("inf")
    while time.monotonic() < t_stop:
        if not measuring and time.monotonic() >= t_end_warm:
            measuring, t0, cpu0, ccpu0 = True, time.time(), topo.router_cpu_s(), topo.cells_cpu_s(n)
            t_stop = time.monotonic() + args.measure_s
        for c, arm in slots:
            c.send(arm)
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))
    t1, cpu1, ccpu1 = time.time(), topo.router_cpu_s(), topo.cells_cpu_s(n)
    time.sleep(1.0)  # the last answers
    rtts = [(r, b) for c in topo.controllers[:n] for (t, r, b) in list(c.rtts) if t0 <= t <= t1]
    lost = sum(c.unanswered() for c in topo.controllers[:n])
    return {"t0": t0, "t1": t1, "cpu_s": cpu1 - cpu0, "cell_cpu_s": ccpu1 - ccpu0, "rtts": rtts, "lost": lost, "load": os.getloadavg()[0]}


def _row(topo: str, n: int, w: dict[str, Any], seen: dict[str, Any], camera_hz: float) -> dict[str, Any]:
    t0, t1 = w["t0"], w["t1"]
    dur = t1 - t0
    cells = {f"scale{i}" for i in range(n)}
    imgs = [(t, k, s) for t, k, s in seen["images"] if t0 <= t <= t1 and k.split("/", 2)[1] in cells]
    published = 0
    for key in {k for _, k, _ in imgs}:
        seqs = [s for _, k, s in imgs if k == key]
        published += max(seqs) - min(seqs) + 1
    joints = sum(c for cell, per in seen["joints"].items() if cell in cells
                 for b, c in per.items() if t0 * 10 <= int(b) < t1 * 10)
    ms = np.asarray(w["rtts"], dtype=float).reshape(-1, 2) * 1e3
    rtt_ms, back_ms = ms[:, 0], ms[:, 1]

    def p(q: float, a: npt.NDArray[np.float64] = rtt_ms) -> float:
        return round(float(np.percentile(a, q)), 3) if a.size else float("nan")

    cpu_pct = 100.0 * w["cpu_s"] / dur
    return {
        "topology": topo, "cells": n, "rtt_p50_ms": p(50), "rtt_p99_ms": p(99), "rtt_samples": int(rtt_ms.size),
        "return_leg_p50_ms": p(50, back_ms), "return_leg_p99_ms": p(99, back_ms),
        "targets_unanswered": w["lost"],
        "images_target_per_s": round(camera_hz * len(ARMS) * n, 1),
        "images_published_per_s": round(published / dur, 1), "images_delivered_per_s": round(len(imgs) / dur, 1),
        "images_delivered_ratio": round(len(imgs) / published, 3) if published else 0.0,
        "image_mb_s_delivered": round(len(imgs) * W * H * 3 / dur / 1e6, 1),
        "joint_states_delivered_per_s": round(joints / dur, 1), "joint_states_target_per_s": 500 * len(ARMS) * n,
        "router_cpu_pct": round(cpu_pct, 1), "router_cpu_per_cell_pct": round(cpu_pct / n, 1),
        "cell_cpu_per_cell_pct": round(100.0 * w["cell_cpu_s"] / dur / n, 1),
        "load_average_1min": round(w["load"], 1),
    }


def _run_topology(name: str, args: argparse.Namespace, env: dict[str, str]) -> list[dict[str, Any]]:
    topo = _Topology(name, env, args.counts)
    windows: list[tuple[int, dict[str, Any]]] = []
    try:
        topo.start_consumer()
        for n in sorted({int(c) for c in args.counts.split(",") if c.strip()}):
            topo.grow(n, args.camera_hz, args.cell)
            windows.append((n, _window(topo, n, args)))
            print(f"{name}: {n} cell(s) measured", flush=True)
        seen = topo.stop_consumer()
    finally:
        topo.close()
    return [_row(name, n, w, seen, args.camera_hz) for n, w in windows]


def _ratio(rows: list[dict[str, Any]], topo: str, field: str = "rtt_p99_ms") -> float | None:
    by = {r["cells"]: r for r in rows if r["topology"] == topo}
    if 1 not in by or 4 not in by or not by[1][field]:
        return None
    return round(float(by[4][field]) / float(by[1][field]), 3)


def run(args: argparse.Namespace) -> int:
    if args.role == "cell":
        return _cell(args)
    if args.role == "camera":
        return _camera(args)
    if args.role == "consumer":
        return _consumer(args)
    env = dict(os.environ, PICKBUS_LOG_LEVEL="warning", PICKBUS_LOG_FORMAT="json")
    rows: list[dict[str, Any]] = []
    for name in [t for t in args.topologies.split(",") if t]:
        if name not in ("one_router", "two_routers"):
            print(f"unknown topology {name!r}", file=sys.stderr)
            return 2
        rows += _run_topology(name, args, env)
    for r in rows:
        print(f"{r['topology']:<12} {r['cells']} cell(s): control rtt p50 {r['rtt_p50_ms']:.2f} ms p99 "
              f"{r['rtt_p99_ms']:.2f} ms ({r['rtt_samples']}; return leg p99 {r['return_leg_p99_ms']:.2f} ms); "
              f"images {r['images_delivered_per_s']:.0f}/"
              f"{r['images_published_per_s']:.0f} published/{r['images_target_per_s']:.0f} target per s "
              f"({r['image_mb_s_delivered']:.0f} MB/s); joint states {r['joint_states_delivered_per_s']:.0f}/"
              f"{r['joint_states_target_per_s']} per s; router cpu {r['router_cpu_per_cell_pct']:.1f} % per cell")
    ratio, ratio2 = _ratio(rows, "one_router"), _ratio(rows, "two_routers")
    print(f"control rtt p99 4 cells / 1 cell: one router {ratio}, two routers {ratio2} (goal <= 2)")
    if args.json:
        ratios = [r for r in (ratio, ratio2) if r is not None]
        print(json.dumps({"cell_kind": args.cell, "cell_description": CELL_KINDS[args.cell], "cells": rows,
                          "rtt_p99_ratio_4_vs_1": ratio, "rtt_p99_ratio_4_vs_1_two_routers": ratio2,
                          "return_leg_p99_ratio_4_vs_1": _ratio(rows, "one_router", "return_leg_p99_ms"),
                          "goal_met": bool(ratios) and all(r <= 2.0 for r in ratios),
                          "load_average": [round(x, 2) for x in os.getloadavg()], "cores": os.cpu_count()}))
    return 0
