"""``pickbus bench link``: a two-router cell through Toxiproxy under five links; the control round
trip, sensor delivery, a 5 s cut and memory, measured with the code as it is.

The cell (all on 127.0.0.1): router A (``router-robot``) and router B (``router-compute``) as
``pickbus router`` processes, meshed only through a real ``toxiproxy-server``
(:class:`pickbus.testing.link.RouterLink`: each router's peer is a proxy to the other one), with the
two-host deployment's link settings (its transport lease: :func:`~pickbus.testing.link.start_routers`).
On A,
the robot host: one synthetic cell process (:class:`pickbus.testing.synthetic_cell.SyntheticCell`:
both arms behind the REAL bridge arm channel, lease and limits checks, ``command_result``, the
ruckig tracker, on kinematic robots; joint state of both arms at 500 Hz, two 800x448 RGB8 cameras at
``--camera-hz``: full sensor traffic, about 64 MB/s at 30 Hz). On B, the compute host: a consumer
process subscribing every image and joint state (as perception and the strategy would) and this
process's controller, which holds the red arm's lease (:class:`pickbus.client.lease.Lease`, with the
deployment's strategy's heartbeat) and
sends a joint target every ``1/--rate`` s (two poses 0.05 rad apart alternating), each timed from
the put to its ``command_result``. A watcher on A (this process) reads the red arm's joint state
on the robot side.

Scenarios (each ``--warmup-s`` then ``--measure-s`` wall s, in this order, each on a fresh cell: all
the processes above started anew, so no backlog or broken session carries over):

- ``clean``: no toxic; ``lan``: 1 ms latency, 1 Gbit/s; ``wifi``: 10 ms +- 5 ms jitter, 50 Mbit/s
  (each toxic on both streams of both proxies: paid each way);
- ``slow_consumer``: clean link plus one more process on B whose image subscriber
  (:meth:`pickbus.bus.node.Node.subscribe`, a callback) takes 1 s per image;
- ``cut_5s``: clean link, cut for 5 s (``--cut-mode``: ``disable`` = both proxies disabled, their
  connections closed; ``timeout`` = a timeout toxic holding every byte) in the middle of the window,
  at a moment the red arm moves (faster than 0.05 rad/s, waited for up to 3 s), while the
  controller keeps sending.

Per scenario: control round trip p50/p99 (ms, accepted results of the targets sent in the window),
targets sent, late (no result 2 s after the window) and unanswered (none 5 s later either: lost;
outside the cut), refusals by code, joint states per s delivered to the consumer on B (target
1000: two arms at 500 Hz), images per s published (from the header sequence numbers), delivered and
dropped (published - delivered) at the consumer (and at the slow consumer), peak RSS (``VmHWM`` of
``/proc/<pid>/status``, MB) of each process over the scenario. For the cut: ms from the cut to the red arm at
rest on A (every joint velocity below 1e-3 rad/s from then to the end of the cut); s from
the link's return to the first accepted command result of a target sent after it (the control
path RUNNING again), and to the first joint state at the consumer.
JSON keys: ``scenarios`` (the rows), ``control_p99_ratio_wifi_vs_clean``,
``control_p99_ratio_slow_consumer_vs_clean``, ``stopped_after_cut_ms``, ``resumed_after_cut_s``,
``control_messages_lost`` (unanswered targets of every scenario outside the cut),
``peak_rss_mb``, ``load_average``.

A recorder (``pickbus record``, wall-timed, its Foxglove channels on) records the whole cell on B
in every scenario, as the compute host's recorder would (``--no-recorder``: none): its peak RSS is
in the rows, and each row's ``recording`` says what its file holds (MB, messages, the gaps it
marked: ``recorder/gap``, a RecordingGap per service it lost sight of and how long, read back from
the file with the ``mcap`` library).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.bus.wire import read_header
from pickbus.client.lease import Lease
from pickbus.errors import PickbusError
from pickbus.mcap.reader import Recording
from pickbus.testing.link import PRESETS, CutMode, RouterLink, deployment_heartbeat_ms, start_routers
from pickbus.testing.procs import Proc, start_proc
from pickbus.testing.synthetic_cell import process_argv
from pickbus.testing.toxiproxy import MAKE_TARGET, ToxiproxyError, ToxiproxyServer
from pickbus.v1 import camera_pb2, common_pb2, robot_pb2
from pickbus.world.config import load_world

HELP = "A two-router cell through Toxiproxy (clean, lan, wifi, slow consumer, 5 s cut): control round trip, " \
       "sensor delivery, stop and resume after a cut, peak RSS."

CLI = [sys.executable, "-m", "pickbus.cli.main"]
CELL = "link"
ARMS = ("red", "blue")
ARM = "red"  #: the arm the controller drives
SCENARIOS = ("clean", "lan", "wifi", "slow_consumer", "cut_5s")
CUT_S = 5.0
AT_REST_RAD_S = 1e-3
MOVING_RAD_S = 0.05  #: the cut waits (up to 3 s) for the arm to move faster than this
ANSWER_S = 2.0  #: a target without a result this long after its scenario's window is late
LOST_AFTER_S = 5.0  #: ... and lost when it still has none this long after that
_RESULT = "RESULT "


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print a JSON object as the last line")
    parser.add_argument("--measure-s", type=float, default=15.0, help="measured window per scenario (wall s)")
    parser.add_argument("--warmup-s", type=float, default=3.0, help="settling time before each window (wall s)")
    parser.add_argument("--rate", type=float, default=25.0, help="joint targets per second")
    parser.add_argument("--camera-hz", type=float, default=30.0, help="images per camera and second")
    parser.add_argument("--jpeg-quality", type=int, default=0,
                        help="the cameras send JPEG of this quality (1-100; 0: raw RGB8, the default)")
    parser.add_argument("--scenarios", default=",".join(SCENARIOS), help="comma-separated, of " + ",".join(SCENARIOS))
    parser.add_argument("--cut-mode", choices=("disable", "timeout"), default="disable",
                        help="how cut_5s cuts the link: proxies disabled, or a timeout toxic holding every byte")
    parser.add_argument("--no-recorder", action="store_true", help="no recorder on the compute host")
    parser.add_argument("--role", choices=("consumer", "slow"), default=None, help=argparse.SUPPRESS)
    parser.add_argument("--router", default=None, help=argparse.SUPPRESS)


# ------------------------------------------------------------------------------------- helper roles
def _consumer(args: argparse.Namespace) -> int:
    """Every image and joint state of the cell on router B; at SIGTERM one RESULT line: images as
    (wall s, key, header seq), joint states as wall s of arrival."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    images: list[tuple[float, str, int]] = []
    joints: list[float] = []
    now = time.time

    def on_image(sample: Any) -> None:
        seq, _ = read_header(sample.payload.to_bytes())
        images.append((now(), str(sample.key_expr), seq))

    def on_joint(_sample: Any) -> None:
        joints.append(now())

    with Node("link-consumer", BusConfig(cell=CELL, connect=(args.router,)), clock=False) as node:
        subs = [node.session.declare_subscriber(keys.CAMERA_IMAGE.template.format(cell=CELL, arm="*"), on_image),
                node.session.declare_subscriber(keys.JOINT_STATE.template.format(cell=CELL, arm="*"), on_joint)]
        print("ready", flush=True)
        stop.wait()
        for s in subs:
            s.undeclare()
    print(_RESULT + json.dumps({"images": images, "joints": joints}), flush=True)
    return 0


def _slow(args: argparse.Namespace) -> int:
    """A slow consumer on router B: an image subscriber whose callback takes 1 s per image."""
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    got: list[tuple[float, int]] = []

    def on_image(msg: camera_pb2.CameraImage) -> None:
        got.append((time.time(), msg.header.seq))
        time.sleep(1.0)  # the slow consumer: 1 s per image, in the subscriber's own handler

    with Node("link-slow-consumer", BusConfig(cell=CELL, connect=(args.router,)), clock=False) as node:
        node.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage, on_image, arm="*")
        print("ready", flush=True)
        stop.wait()
    print(_RESULT + json.dumps({"images": got}), flush=True)
    return 0


# ------------------------------------------------------------------------------------- measurement
def _rss_mb(pid: int) -> dict[str, float]:
    """Resident set size now and its peak (``VmRSS``, ``VmHWM``), MB; {} when the process is gone."""
    out: dict[str, float] = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(("VmRSS:", "VmHWM:")):
                k, v = line.split(":", 1)
                out[k] = round(int(v.split()[0]) / 1024.0, 1)
    except OSError:
        pass
    return out


class _Controller:
    """Joint targets to the red arm from router B under its lease; round trips timed."""

    def __init__(self, router: str) -> None:
        self.node = Node("link-control", BusConfig(cell=CELL, connect=(router,)), clock=False)
        q0 = np.asarray(load_world().panda.neutral, dtype=float)
        self.poses = [q0, q0 + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])]
        # the deployment's strategy's lease heartbeat: a stalled link brakes the arm as it would there
        self.lease = Lease(self.node, ARM, timeout_s=1.0, heartbeat_ms=deployment_heartbeat_ms())
        self.pub = self.node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=ARM)
        self.sent: dict[int, tuple[float, str]] = {}  # id -> (perf s, lease id)
        self.sent_at: dict[int, float] = {}  # id -> wall s, every target ever sent
        self.results: list[tuple[float, float, int]] = []  # (wall s at the answer, round trip s, id)
        self.refused: dict[str, int] = {}
        self.lease_failures = 0
        self._lock = threading.Lock()
        self._id = 0
        self.node.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, self._on_result, arm=ARM)

    def _on_result(self, res: robot_pb2.CommandResult) -> None:
        t = time.perf_counter()
        with self._lock:
            sent = self.sent.pop(res.command_id, None)
        if sent is None:
            return
        if res.accepted:
            with self._lock:
                self.results.append((time.time(), t - sent[0], res.command_id))
        else:
            name = robot_pb2.RefusalCode.Name(res.code)
            with self._lock:
                self.refused[name] = self.refused.get(name, 0) + 1
            if res.code == robot_pb2.NOT_LEASE_HOLDER:
                self.lease.refused(sent[1], res.message)

    def send(self) -> None:
        """One target under the lease (acquired first when not held; a failed acquire is counted)."""
        try:
            lease = self.lease.ensure()
        except PickbusError:
            self.lease_failures += 1
            return
        self._id += 1
        msg = robot_pb2.JointTarget(command_id=self._id, position=self.poses[self._id // 2 % 2].tolist(),
                                    velocity_scale=0.3, lease=lease)
        with self._lock:
            self.sent[self._id] = (time.perf_counter(), lease)
            self.sent_at[self._id] = time.time()
        self.pub.put(msg)

    def unanswered(self, t0: float, t1: float, skip: tuple[float, float] | None = None) -> int:
        """Targets sent in [t0, t1] wall s (outside ``skip``) with no result at all."""
        with self._lock:
            pending = [self.sent_at[i] for i in self.sent]
        return sum(1 for t in pending if t0 <= t <= t1 and not (skip and skip[0] <= t <= skip[1]))

    def close(self) -> None:
        self.node.close()


class _Watcher:
    """The red arm's joint state on router A (the robot host): (wall s, fastest joint rad/s)."""

    def __init__(self, router: str) -> None:
        self.node = Node("link-watch", BusConfig(cell=CELL, connect=(router,)), clock=False)
        self.speeds: list[tuple[float, float]] = []
        self.node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, self._on, arm=ARM)

    def _on(self, js: robot_pb2.JointState) -> None:
        self.speeds.append((time.time(), max((abs(v) for v in js.velocity), default=0.0)))

    def close(self) -> None:
        self.node.close()


class _Rig:
    """Toxiproxy, the two routers through it, the cell on A, the consumer on B."""

    def __init__(self, args: argparse.Namespace, env: dict[str, str]) -> None:
        self.env = env
        self.tp = ToxiproxyServer()
        self.a, self.b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
        self.link = RouterLink(self.tp, self.a, self.b)
        self.procs: dict[str, Proc] = start_routers(self.link, self.a, self.b, CELL, env)
        time.sleep(1.0)
        role = [*CLI, "bench", "link", "--camera-hz", str(args.camera_hz), "--jpeg-quality", str(args.jpeg_quality)]
        self.procs["bridge"] = start_proc("link-cell", process_argv(self.a, CELL, args.camera_hz, args.jpeg_quality),
                                          env)
        self.procs["consumer"] = self._ready(start_proc("link-consumer", [*role, "--role", "consumer",
                                                                          "--router", self.b], env))
        self.rec_dir = Path(tempfile.mkdtemp(prefix="pickbus-link-rec-"))
        if not args.no_recorder:
            self.procs["recorder"] = start_proc("link-recorder", [
                *CLI, "record", "-o", f"{self.rec_dir}/", "--cell", CELL, "--router", self.b, "--name", "recorder",
                "--time-source", "wall"], env)
        self.watcher = _Watcher(self.a)
        self.controller = _Controller(self.b)
        deadline = time.monotonic() + 60.0
        while not self.controller.results and time.monotonic() < deadline:  # the path is up end to end
            self.controller.send()
            time.sleep(0.1)
        if not self.controller.results:
            raise RuntimeError("no command result through the link within 60 s")

    def _ready(self, p: Proc) -> Proc:
        deadline = time.monotonic() + 30.0
        while "ready" not in p.log() and time.monotonic() < deadline:
            time.sleep(0.1)
        return p

    def start_slow(self) -> Proc:
        p = self._ready(start_proc("link-slow", [*CLI, "bench", "link", "--role", "slow", "--router", self.b],
                                   self.env))
        self.procs["slow_consumer"] = p
        return p

    def rss(self) -> dict[str, dict[str, float]]:
        procs = {**{n: p.popen.pid for n, p in self.procs.items() if p.alive()}, "toxiproxy": self.tp.proc.popen.pid,
                 "bench (controller, watcher)": os.getpid()}
        return {n: _rss_mb(pid) for n, pid in procs.items()}

    def close(self) -> dict[str, Any]:
        """Stop everything; the consumer's RESULT."""
        self.controller.close()
        self.watcher.close()
        seen: dict[str, Any] = {"images": [], "joints": []}
        cons = self.procs["consumer"]
        cons.stop(30.0)
        line = next((ln for ln in cons.log().splitlines() if ln.startswith(_RESULT)), None)
        if line:
            seen = json.loads(line[len(_RESULT):])
        if "recorder" in self.procs:
            self.procs["recorder"].stop(60.0)
            seen["recording"] = read_recording(self.rec_dir)
        for name in ("slow_consumer", "bridge", "router-compute", "router-robot"):
            if name in self.procs and self.procs[name].alive():
                self.procs[name].stop()
        self.tp.stop()
        shutil.rmtree(self.rec_dir, ignore_errors=True)
        return seen


def read_recording(folder: Path) -> dict[str, Any]:
    """What the recorder's file in ``folder`` holds: MB, messages, and its gaps (closed RecordingGaps:
    service, wall s), read as ``pickbus play`` reads a file (:class:`pickbus.mcap.reader.Recording`)."""
    files = sorted(folder.glob("*.mcap"))
    if not files:
        return {"files": 0}
    rec = Recording(files[0])
    try:
        gap_key = keys.RECORDING_GAP.expr(CELL)
        cids = [cid for cid, ch in rec.channels.items() if ch.topic == gap_key]
        closed = (common_pb2.RecordingGap.FromString(data) for _cid, _t, data in rec.messages(0, 2**63 - 1, cids))
        gaps = [{"service": g.service, "wall_s": round(g.wall_s, 2)} for g in closed if g.end_ns]
        messages = int(rec.statistics.message_count)
    finally:
        rec.close()
    return {"files": len(files), "mb": round(sum(p.stat().st_size for p in files) / 1e6, 1), "messages": messages,
            "gaps": gaps}


def _drive(rig: _Rig, until: float, period: float, t_next: float,
           on_tick: Any = None) -> float:
    """Send targets every ``period`` until wall-monotonic ``until``; ``on_tick()`` between targets."""
    while time.monotonic() < until:
        rig.controller.send()
        if on_tick is not None:
            on_tick()
        t_next += period
        time.sleep(max(0.0, t_next - time.monotonic()))
    return t_next


def _scenario(rig: _Rig, name: str, args: argparse.Namespace) -> dict[str, Any]:
    """Run one scenario; the window's raw data (wall bounds, cut times, slow consumer's images)."""
    rig.link.apply(name if name in PRESETS else "clean")
    slow = rig.start_slow() if name == "slow_consumer" else None
    period = 1.0 / args.rate
    t_next = time.monotonic()
    t_next = _drive(rig, time.monotonic() + args.warmup_s, period, t_next)
    w: dict[str, Any] = {"name": name, "t0": time.time()}
    if name != "cut_5s":
        _drive(rig, time.monotonic() + args.measure_s, period, t_next)
    else:
        half = max(1.0, (args.measure_s - CUT_S) / 2)
        t_next = _drive(rig, time.monotonic() + half, period, t_next)
        # cut while the arm moves (up to 3 s more), so the stop is measured from motion
        moving_by = time.monotonic() + 3.0
        while not (rig.watcher.speeds and rig.watcher.speeds[-1][1] > MOVING_RAD_S) and time.monotonic() < moving_by:
            t_next = _drive(rig, time.monotonic() + period, period, t_next)
        w["speed_at_cut"] = rig.watcher.speeds[-1][1] if rig.watcher.speeds else None
        mode: CutMode = args.cut_mode
        rig.link.cut(mode)
        w["t_cut"] = time.time()
        t_next = _drive(rig, time.monotonic() + CUT_S, period, t_next)
        rig.link.restore()
        w["t_back"] = time.time()
        n0 = len(rig.controller.results)

        def resumed() -> bool:
            return any(t > w["t_back"] and rig.controller.sent_at.get(i, 0.0) > w["t_back"]
                       for t, _, i in rig.controller.results[n0:])

        deadline = time.monotonic() + 30.0
        while not resumed() and time.monotonic() < deadline:
            t_next = _drive(rig, time.monotonic() + period, period, t_next)
        w["t_resumed"] = next((t for t, _, i in rig.controller.results[n0:]
                               if t > w["t_back"] and rig.controller.sent_at.get(i, 0.0) > w["t_back"]), None)
        _drive(rig, time.monotonic() + half, period, t_next)
    w["t1"] = time.time()
    time.sleep(ANSWER_S)  # the last answers
    sent_at = dict(rig.controller.sent_at)
    w["rtts"] = [r for _, r, i in list(rig.controller.results) if w["t0"] <= sent_at.get(i, 0.0) <= w["t1"]]
    w["sent"] = sum(1 for t in sent_at.values() if w["t0"] <= t <= w["t1"])
    w["late"] = rig.controller.unanswered(w["t0"], w["t1"])  # no result ANSWER_S after the window
    w["refused"] = dict(rig.controller.refused)
    rig.controller.refused.clear()
    w["lease_failures"] = rig.controller.lease_failures
    rig.controller.lease_failures = 0
    w["load"] = os.getloadavg()[0]
    w["rss"] = rig.rss()
    if slow is not None:
        slow.stop(20.0)
        line = next((ln for ln in slow.log().splitlines() if ln.startswith(_RESULT)), None)
        w["slow_images"] = json.loads(line[len(_RESULT):])["images"] if line else []
        del rig.procs["slow_consumer"]
    if name == "cut_5s":
        w["speeds"] = [(t, v) for t, v in list(rig.watcher.speeds) if w["t_cut"] - 1.0 <= t <= w["t_back"]]
    rig.watcher.speeds.clear()
    print(f"{name}: measured", flush=True)
    return w


def at_rest_since(speeds: list[tuple[float, float]], below: float = AT_REST_RAD_S) -> float | None:
    """The time of the first sample from which every later one of ``speeds`` ((t, fastest joint))
    is below ``below``: the arm came to rest and stayed (a reversal passing through 0 does not
    count); None when the last sample still moves."""
    since = None
    for t, v in speeds:
        if v >= below:
            since = None
        elif since is None:
            since = t
    return since


def _p(a: list[float], q: float) -> float | None:
    return round(float(np.percentile(np.asarray(a) * 1e3, q)), 3) if a else None


def _row(w: dict[str, Any], seen: dict[str, Any], camera_hz: float) -> dict[str, Any]:
    t0, t1 = w["t0"], w["t1"]
    dur = t1 - t0
    imgs = [(t, k, s) for t, k, s in seen["images"] if t0 <= t <= t1]
    published = 0
    for key in {k for _, k, _ in imgs}:
        seqs = [s for _, k, s in imgs if k == key]
        published += max(seqs) - min(seqs) + 1
    joints = sum(1 for t in seen["joints"] if t0 <= t <= t1)
    row: dict[str, Any] = {
        "scenario": w["name"], "window_s": round(dur, 1),
        "control_p50_ms": _p(w["rtts"], 50), "control_p99_ms": _p(w["rtts"], 99),
        "control_max_ms": _p(w["rtts"], 100), "control_samples": len(w["rtts"]), "targets_sent": w["sent"],
        "targets_late": w["late"], "targets_unanswered": w["lost"], "refused": w["refused"], "lease_failures": w["lease_failures"],
        "joint_states_per_s": round(joints / dur, 1), "joint_states_target_per_s": 500 * len(ARMS),
        "images_target_per_s": round(camera_hz * len(ARMS), 1),
        "images_published_per_s": round(published / dur, 1), "images_delivered_per_s": round(len(imgs) / dur, 1),
        "images_dropped_per_s": round((published - len(imgs)) / dur, 1),
        "peak_rss_mb": {n: r.get("VmHWM") for n, r in w["rss"].items()},
        "rss_now_mb": {n: r.get("VmRSS") for n, r in w["rss"].items()},
        "load_average_1min": round(w["load"], 2),
    }
    if "recording" in seen:
        row["recording"] = seen["recording"]
    if "slow_images" in w:
        got = [(t, s) for t, s in w["slow_images"] if t0 <= t <= t1]
        row["slow_consumer_images_per_s"] = round(len(got) / dur, 2)
    if w["name"] == "cut_5s":
        t_cut, t_back = w["t_cut"], w["t_back"]
        after = [(t, v) for t, v in w["speeds"] if t >= t_cut]
        rest = at_rest_since(after)
        before = [v for t, v in w["speeds"] if t < t_cut]
        row["cut_mode"] = w.get("cut_mode", "")
        row["arm_speed_before_cut_rad_s"] = round(max(before), 4) if before else None
        row["arm_speed_at_cut_rad_s"] = round(w["speed_at_cut"], 4) if w["speed_at_cut"] is not None else None
        row["stopped_after_cut_ms"] = round((rest - t_cut) * 1e3, 1) if rest is not None else None
        row["arm_speed_at_end_of_cut_rad_s"] = round(after[-1][1], 5) if after else None
        row["joint_states_on_robot_during_cut"] = len(after)
        row["resumed_after_cut_s"] = round(w["t_resumed"] - t_back, 3) if w["t_resumed"] else None
        js_back = next((t for t in seen["joints"] if t > t_back), None)
        row["sensor_resumed_after_cut_s"] = round(js_back - t_back, 3) if js_back else None
        row["targets_lost_in_cut"] = w["lost_in_cut"]
        cut_imgs = [t for t, _, _ in seen["images"] if t_cut + 0.5 <= t <= t_back]
        row["images_delivered_during_cut"] = len(cut_imgs)
    return row


def _ratio(rows: dict[str, dict[str, Any]], a: str, b: str) -> float | None:
    if a not in rows or b not in rows or not rows[a]["control_p99_ms"] or not rows[b]["control_p99_ms"]:
        return None
    return round(float(rows[a]["control_p99_ms"]) / float(rows[b]["control_p99_ms"]), 3)


def run(args: argparse.Namespace) -> int:
    if args.role == "consumer":
        return _consumer(args)
    if args.role == "slow":
        return _slow(args)
    names = [s for s in args.scenarios.split(",") if s]
    bad = [s for s in names if s not in SCENARIOS]
    if bad:
        print(f"unknown scenario(s) {bad}; valid: {', '.join(SCENARIOS)}", file=sys.stderr)
        return 2
    env = dict(os.environ, PICKBUS_LOG_LEVEL="warning", PICKBUS_LOG_FORMAT="json")
    rows: dict[str, dict[str, Any]] = {}
    for name in names:  # a fresh cell per scenario: no backlog or broken session carries over
        try:
            rig = _Rig(args, env)
        except ToxiproxyError as exc:
            print(f"{exc} (`{MAKE_TARGET}`)", file=sys.stderr)
            return 2
        try:
            w = _scenario(rig, name, args)
            w["cut_mode"] = args.cut_mode
            time.sleep(LOST_AFTER_S)  # what is still unanswered now is lost, not late
            skip = (w["t_cut"], w["t_resumed"] or w["t1"]) if name == "cut_5s" else None
            w["lost"] = rig.controller.unanswered(w["t0"], w["t1"], skip)
            w["lost_in_cut"] = rig.controller.unanswered(w["t0"], w["t1"]) - w["lost"]
        finally:
            seen = rig.close()
        rows[name] = _row(w, seen, args.camera_hz)
    for r in rows.values():
        print(f"{r['scenario']:<14} control p50 {r['control_p50_ms']} ms p99 {r['control_p99_ms']} ms "
              f"({r['control_samples']} of {r['targets_sent']} sent, {r['targets_unanswered']} unanswered); "
              f"joint states {r['joint_states_per_s']}/{r['joint_states_target_per_s']} per s; images "
              f"{r['images_delivered_per_s']} delivered, {r['images_dropped_per_s']} dropped of "
              f"{r['images_published_per_s']} published per s")
    cut = rows.get("cut_5s", {})
    if cut:
        print(f"cut ({args.cut_mode}): arm at rest {cut['stopped_after_cut_ms']} ms after the cut; control "
              f"RUNNING {cut['resumed_after_cut_s']} s after the link's return; gaps the recorder marked: "
              f"{cut.get('recording', {}).get('gaps', 'no recorder')}")
    peak: dict[str, float] = {}
    for r in rows.values():
        for n, v in r["peak_rss_mb"].items():
            if v is not None:
                peak[n] = max(peak.get(n, 0.0), v)
    print("peak RSS MB: " + ", ".join(f"{n} {v}" for n, v in peak.items()))
    if args.json:
        print(json.dumps({
            "scenarios": list(rows.values()),
            "control_p99_ratio_wifi_vs_clean": _ratio(rows, "wifi", "clean"),
            "control_p99_ratio_slow_consumer_vs_clean": _ratio(rows, "slow_consumer", "clean"),
            "stopped_after_cut_ms": cut.get("stopped_after_cut_ms"),
            "resumed_after_cut_s": cut.get("resumed_after_cut_s"),
            "control_messages_lost": sum(r["targets_unanswered"] for r in rows.values()),
            "peak_rss_mb": peak,
            "measure_s": args.measure_s, "rate_hz": args.rate, "camera_hz": args.camera_hz, "jpeg_quality": args.jpeg_quality,
            "load_average": [round(x, 2) for x in os.getloadavg()], "cores": os.cpu_count()}))
    return 0
