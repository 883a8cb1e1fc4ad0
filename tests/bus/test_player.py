"""`pickbus play` as a real process behind a real router: order and timing, rate, topic and time
windows, the bus clock, latched data for late subscribers, and `--replace SERVICE` with a live
instance of that service.

The issue asks for "--replace perception with a live perception service yields detections matching
the recorded ones". The test is parametrised on the live instance that replaces perception:
``tinyperc`` (a tiny, deterministic stand-in this file implements, ``python tests/bus/test_player.py
--tiny-service``: CameraImage in, BlockDetections out on perception's keys) and ``perception`` (the
real sim bridge recorded with the real perception service, then replayed with a fresh perception
instance; ~20 s) both run.
"""

from __future__ import annotations

import signal
import sys
import threading
import time


def _tiny_service_main(argv: list[str]) -> int:
    """A live stand-in for perception in the --replace test: every CameraImage on
    ``robot/<arm>/camera/image`` gives one BlockDetections on ``perception/<arm>/detections``,
    computed from the pixels only (so the replayed images must reproduce it exactly)."""
    import argparse
    import functools

    import numpy as np

    from pickbus.bus import keys
    from pickbus.bus.config import BusConfig
    from pickbus.bus.node import Node
    from pickbus.v1 import camera_pb2, perception_pb2

    p = argparse.ArgumentParser()
    p.add_argument("--tiny-service", action="store_true")
    p.add_argument("--name", default="tinyperc")
    a = p.parse_args(argv)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Node(a.name, BusConfig.from_env(), clock=False) as node:
        pubs = {arm: node.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=arm) for arm in keys.ARMS}

        def handle(img: camera_pb2.CameraImage, arm: str) -> None:
            px = np.frombuffer(img.data, np.uint8)
            out = perception_pb2.BlockDetections(image_seq=img.header.seq)
            d = out.detections.add(block_id=f"blk{img.header.seq % 3}", confidence=float(px[0]) / 255.0,
                                   image_stamp_ns=img.header.stamp_ns)
            d.pose.position.x = float(px.mean()) / 255.0
            d.pose.position.y = float(px[::7].std()) / 255.0
            d.pose.position.z = img.width / 1000.0
            d.pose.orientation.w = 1.0
            out.header.stamp_ns = img.header.stamp_ns
            pubs[arm].put(out, frame_id=a.name)

        for arm in keys.ARMS:
            node.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage, functools.partial(handle, arm=arm), arm=arm)
        print("ready", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__" and "--tiny-service" in sys.argv:
    sys.exit(_tiny_service_main(sys.argv[1:]))

# ---- the tests -------------------------------------------------------------------------------
import json  # noqa: E402
import subprocess  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import zenoh  # noqa: E402
from google.protobuf.message import Message  # noqa: E402

from pickbus.bus import keys  # noqa: E402
from pickbus.bus.codec import decode  # noqa: E402
from pickbus.bus.config import BusConfig  # noqa: E402
from pickbus.bus.node import Node  # noqa: E402
from pickbus.bus.wire import encoding_string, read_header  # noqa: E402
from pickbus.mcap.writer import McapWriter  # noqa: E402
from pickbus.v1 import camera_pb2, common_pb2, perception_pb2, robot_pb2  # noqa: E402
from pickbus.testing.procs import Proc, proc_env, start_proc  # noqa: E402

CLI = [sys.executable, "-m", "pickbus.cli.main"]
T0 = 3_000_000_000  # recorded log times start at 3 s (sim time)
#: A latched key of a recording (relative to the cell). Not a key-table row: recordings may hold any
#: key, and the recorder marks ``**/intrinsics`` latched by default.
INTRINSICS = "robot/red/camera/intrinsics"


def _rel(key: str) -> str:
    """A key relative to its cell: ``pickbus/<cell>/robot/red/x`` -> ``robot/red/x``."""
    return key.split("/", 2)[2]


def make_recording(path: Path, *, cell: str = "rec", seconds: float = 2.0, js_hz: float = 200.0,
                   img_hz: float = 10.0, clock_hz: float = 0.0, latched_at: float | None = None,
                   status_hz: float = 2.0) -> dict[tuple[str, int], int]:
    """A synthetic recording with exact log times (what the recorder would write: channel metadata,
    encodings, seq/publish times). Returns (relative key, seq) -> log time."""
    rows = [(keys.JOINT_STATE, js_hz), (keys.CAMERA_IMAGE, img_hz), (keys.ROBOT_STATUS, status_hz)]
    streams: list[tuple[str, float, str]] = [(_rel(row.expr(cell, arm="red")), hz, row.msg_type) for row, hz in rows]
    if clock_hz:
        streams.append((_rel(keys.CLOCK.expr(cell)), clock_hz, keys.CLOCK.msg_type))
    events: list[tuple[int, str, int]] = []
    for rel, hz, _ in streams:
        if hz <= 0:
            continue
        n = int(round(seconds * hz))
        events += [(T0 + int(k * 1e9 / hz), rel, k + 1) for k in range(n)]
    if latched_at is not None:
        events.append((T0 + int(latched_at * 1e9), INTRINSICS, 1))
    events.sort()
    types = {rel: t for rel, _, t in streams}
    types[INTRINSICS] = "pickbus.v1.CameraIntrinsics"
    out: dict[tuple[str, int], int] = {}
    with McapWriter(path) as w:
        w.add_metadata("pickbus", {"cell": cell, "software_version": "test"})
        cids: dict[str, int] = {}
        for rel, type_name in types.items():
            key = f"pickbus/{cell}/{rel}"
            meta = {"zenoh_encoding": encoding_string(type_name), "derived": "false",
                    "service": rel.split("/")[0], "latched": "true" if rel.endswith("intrinsics") else "false"}
            cids[rel] = w.register_channel(key, "protobuf", w.schema_for(type_name), meta)
        # a derived channel: never replayed
        fg = w.register_channel("foxglove/log", "protobuf", w.schema_for("foxglove.Log"), {"derived": "true"})
        w.add_message(fg, T0, T0, 0, b"")
        for t, rel, seq in events:
            msg: Message
            if rel == "robot/red/joint_state":
                msg = robot_pb2.JointState(position=[seq * 1e-3] * 7)
            elif rel == "robot/red/camera/image":
                rng = np.random.default_rng(seq)
                msg = camera_pb2.CameraImage(encoding=camera_pb2.CameraImage.RGB8, width=64, height=48, step=192,
                                             data=rng.integers(0, 255, 64 * 48 * 3, dtype=np.uint8).tobytes())
            elif rel == "robot/red/status":
                msg = common_pb2.ServiceStatus(service="sim")
            elif rel == "clock":
                msg = common_pb2.Clock(sim_time_ns=t, real_time_factor=1.0)
            else:
                msg = camera_pb2.CameraIntrinsics(width=64, height=48, fx=50.0, fy=50.0, cx=32.0, cy=24.0)
            if hasattr(msg, "header"):
                msg.header.seq, msg.header.stamp_ns = seq, t
            w.add_message(cids[rel], t, t, seq if hasattr(msg, "header") else 0, msg.SerializeToString())
            out[(rel, seq)] = t
    return out


class Rx:
    """A raw subscriber on the whole cell recording (relative key, seq, receive time, payload)."""

    def __init__(self, node: Node, glob: str = "**") -> None:
        self.items: list[tuple[str, int, int, bytes]] = []
        self.lock = threading.Lock()
        prefix = keys.cell_keys(node.cell)[:-2]
        self._n = len(prefix)

        def on(sample: zenoh.Sample) -> None:
            t = time.perf_counter_ns()
            if str(sample.key_expr).startswith(prefix + "player/"):
                return  # the player's own status
            data = sample.payload.to_bytes()
            with self.lock:
                self.items.append((str(sample.key_expr)[self._n:], read_header(data)[0], t, data))

        self.sub = node.session.declare_subscriber(prefix + glob, on)  # (glob relative to the cell)

    def close(self) -> list[tuple[str, int, int, bytes]]:
        self.sub.undeclare()
        with self.lock:
            return list(self.items)


def play(bus: BusConfig, file: Path, *args: str, timeout: float = 60.0) -> Proc:
    proc = start_proc("play", [*CLI, "play", str(file), "--no-progress", *args], proc_env(bus))
    proc.popen.wait(timeout)
    assert proc.popen.returncode == 0, proc.log()[-3000:]
    return proc


def test_replay_reproduces_order_and_timing(bus: BusConfig, tmp_path: Path) -> None:
    f = tmp_path / "a.mcap"
    rec = make_recording(f, seconds=2.0)
    with Node("rx", bus, clock=False) as node:
        typed = node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, arm="red", queue_size=1000)
        rx = Rx(node)
        time.sleep(0.3)
        p = play(bus, f, "--rate", "1")
        time.sleep(0.3)
        got = rx.close()
        assert typed.received == 400 and typed.rejected == 0  # the recorded encoding is accepted
    got = [g for g in got if (g[0], g[1]) in rec]
    assert len(got) == len(rec)                        # everything, once
    log_times = [rec[(k, s)] for k, s, _, _ in got]
    assert log_times == sorted(log_times)              # recorded order, across keys
    rx_ns = np.array([t for _, _, t, _ in got], dtype=np.int64)
    lt = np.array(log_times, dtype=np.int64)
    # each message's arrival against the recorded schedule, aligned on the median message (a single
    # late first sample on a loaded machine must not make the rest look early)
    lag = (rx_ns - lt) / 1e9
    lag -= np.median(lag)
    assert np.percentile(lag, 5) > -0.05, np.percentile(lag, [1, 5, 50])   # not played early
    assert np.percentile(lag, 95) < 2.5                                    # generous: loaded 2-core machines
    assert (rx_ns[-1] - rx_ns[0]) / 1e9 >= 0.5 * (lt[-1] - lt[0]) / 1e9    # not played at max rate
    err = np.abs(np.diff(rx_ns) - np.diff(lt)) / 1e6
    assert np.median(err) < 10.0, np.percentile(err, [50, 99])   # timing figures are in the bench


def test_rate_topics_and_window(bus: BusConfig, tmp_path: Path) -> None:
    f = tmp_path / "b.mcap"
    rec = make_recording(f, seconds=2.0)
    with Node("rx", bus, clock=False) as node:
        rx = Rx(node)
        time.sleep(0.3)
        play(bus, f, "--rate", "max")
        time.sleep(0.3)
        fast = [g for g in rx.close() if (g[0], g[1]) in rec]
        assert len(fast) == len(rec)
        assert [rec[(k, s)] for k, s, _, _ in fast] == sorted(rec[(k, s)] for k, s, _, _ in fast)
        rx = Rx(node)
        time.sleep(0.3)
        play(bus, f, "--rate", "2", "--topics", "robot/red/joint_state", "--start", "0.5", "--end", "1.5")
        time.sleep(0.3)
        win = rx.close()
    assert {k for k, *_ in win} == {"robot/red/joint_state"}
    times = [rec[(k, s)] for k, s, _, _ in win]
    assert len(win) == 201 and min(times) == T0 + 500_000_000 and max(times) == T0 + 1_500_000_000
    span = (win[-1][2] - win[0][2]) / 1e9
    assert 0.45 <= span <= 0.5 + 2.0                   # 1 s of recording at rate 2


def test_clock_from_the_recording(bus: BusConfig, tmp_path: Path) -> None:
    with_clock, without = tmp_path / "c1.mcap", tmp_path / "c2.mcap"
    rec = make_recording(with_clock, seconds=1.0, clock_hz=100.0, img_hz=0, status_hz=0, js_hz=50)
    make_recording(without, seconds=1.0, img_hz=0, status_hz=0, js_hz=50)
    with Node("rx", bus, clock=False) as node, Node("follower", bus) as follower:
        clocks: list[common_pb2.Clock] = []
        sub = node.subscribe(keys.CLOCK, common_pb2.Clock, lambda c: clocks.append(c))
        time.sleep(0.3)
        play(bus, with_clock, "--rate", "max")
        time.sleep(0.3)
        assert clocks == []                                    # no --clock: the clock is not replayed
        play(bus, with_clock, "--rate", "1", "--clock")
        time.sleep(0.3)
        assert [c.sim_time_ns for c in clocks] == sorted(t for (k, _), t in rec.items() if k == "clock")
        assert follower.clock.source == "sim" and follower.clock.now_ns() == clocks[-1].sim_time_ns
        clocks.clear()
        play(bus, without, "--rate", "1", "--clock", "--clock-hz", "50")
        time.sleep(0.3)
        sub.undeclare()
    ts = [c.sim_time_ns for c in clocks]
    assert len(ts) >= 10 and ts == sorted(ts)                  # synthesised from the log times
    assert T0 <= ts[0] and ts[-1] <= T0 + 1_000_000_000


def test_latched_data_reaches_a_late_subscriber(bus: BusConfig, tmp_path: Path) -> None:
    f = tmp_path / "l.mcap"
    make_recording(f, seconds=3.0, latched_at=0.0, img_hz=0, status_hz=0, js_hz=20)
    key = f"pickbus/{bus.cell}/{INTRINSICS}"
    proc = start_proc("play", [*CLI, "play", str(f), "--no-progress", "--rate", "1", "--latch-period", "0.3",
                               "--start", "0.5"], proc_env(bus))
    try:
        time.sleep(1.8)  # the only intrinsics message was recorded before --start, and 1.3 s ago
        with Node("late", bus, clock=False) as node:
            latched: list[zenoh.Sample] = []
            raw = node.session.declare_subscriber(key, latched.append)
            deadline = time.monotonic() + 3.0
            while not latched and time.monotonic() < deadline:   # re-published periodically
                time.sleep(0.05)
            raw.undeclare()
            got = decode(latched[0].payload.to_bytes(), str(latched[0].encoding), camera_pb2.CameraIntrinsics)
            assert got.fx == 50.0 and got.width == 64
            replies = list(node.session.get(key, timeout=2.0))   # and answered on query
            ok = [r.ok for r in replies if r.ok is not None]
            assert ok and camera_pb2.CameraIntrinsics.FromString(ok[0].payload.to_bytes()).fy == 50.0
            assert str(ok[0].encoding) == "application/protobuf;pickbus.v1.CameraIntrinsics"
        proc.popen.wait(20)
        assert proc.popen.returncode == 0
    finally:
        proc.stop()


def _start_tiny(bus: BusConfig, name: str) -> Proc:
    proc = start_proc(name, [sys.executable, __file__, "--tiny-service", "--name", name], proc_env(bus))
    deadline = time.monotonic() + 20
    while "ready" not in proc.log():
        assert proc.alive() and time.monotonic() < deadline, proc.log()
        time.sleep(0.05)
    time.sleep(0.3)
    return proc


def _replace_with_real_perception(bus: BusConfig, tmp_path: Path) -> None:
    """Record the sim (red arm) and perception-red, then replay with --replace perception while a
    fresh perception instance runs: its detections must match the recorded ones."""
    out = tmp_path / "perception.mcap"
    cell = bus.cell
    env = proc_env(bus)
    env.setdefault("MUJOCO_GL", "egl")
    env.setdefault("PYOPENGL_PLATFORM", "egl")
    key = keys.DETECTIONS.expr(cell, arm="red")

    def wait_alive(name: str) -> None:
        with Node("probe", bus, clock=False) as node:
            deadline = time.monotonic() + 60
            while name not in node.live_services(0.5):
                assert time.monotonic() < deadline, f"{name} did not come up"
                time.sleep(0.2)

    perc1 = start_proc("perception1", [*CLI, "perception", "--arm", "red", "--name", "perception-red"], env)
    rec = start_proc("record", [*CLI, "record", "-o", str(out), "--no-foxglove"], env)
    try:
        wait_alive("perception-red")
        wait_alive("recorder")
        time.sleep(0.5)
        sim = start_proc("sim", [*CLI, "sim", "--teams", "red", "--seed", "3", "--speed", "1", "--duration", "5"], env)
        wait_alive("sim")
        # look down at the static platform, so perception has blocks to see
        from pickbus.kin import NEUTRAL_Q, ProductionIK, top_down_pose

        ik = ProductionIK().solve(top_down_pose(0.50, -0.169, 0.55, 0.0), np.array(NEUTRAL_Q))
        assert ik.ok
        with Node("client", bus, clock=False) as node:
            results = node.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, arm="red")
            target = node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm="red")
            time.sleep(0.3)
            for _ in range(30):
                target.put(robot_pb2.JointTarget(command_id=1, position=list(ik.q)))
                try:
                    if results.recv(timeout_s=0.3).accepted:
                        break
                except Exception:
                    pass
        sim.popen.wait(120)
        assert sim.popen.returncode == 0, sim.log()[-3000:]
        time.sleep(1.0)
    finally:
        assert rec.stop() == 0
        perc1.stop()
    from mcap_protobuf.decoder import DecoderFactory
    from mcap.reader import make_reader

    recorded: dict[int, dict[str, tuple[float, float, float]]] = {}
    with open(out, "rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, _ch, _m, d in r.iter_decoded_messages(topics=[key]):
            recorded[d.image_seq] = {b.block_id: (b.pose.position.x, b.pose.position.y, b.pose.position.z)
                                     for b in d.detections}
    with_blocks = sum(1 for v in recorded.values() if v)
    assert len(recorded) >= 30 and with_blocks >= 10, f"perception saw blocks in {with_blocks} images only"
    # the re-run on lockstep time, the player its coordinator: every replayed image waits until the live
    # instance is done with it, whatever the machine's load (paced in wall time instead, perception keeps
    # only the latest image when it falls behind, by design: at a quarter of the rate it kept 103 of 116
    # on a starved machine)
    lock_env = {**env, "PICKBUS_CLOCK": "lockstep", "PICKBUS_LOCKSTEP_PARTICIPANTS": "perception-red"}
    perc2 = start_proc("perception2", [*CLI, "perception", "--arm", "red", "--name", "perception-red"], lock_env)
    try:
        wait_alive("perception-red")
        with Node("rx", bus, clock=False) as node:
            dets: list[perception_pb2.BlockDetections] = []
            node.subscribe(keys.DETECTIONS, perception_pb2.BlockDetections, lambda m: dets.append(m), arm="red")
            time.sleep(0.3)
            player = play(bus, out, "--lockstep", "perception-red", "--replace", "perception", "--json")
            summary = next(json.loads(line) for line in reversed(player.log().splitlines())
                           if line.startswith("{") and '"loops"' in line)   # the --json line, among the logs
            deadline = time.monotonic() + 10
            while len(dets) < len(recorded) and time.monotonic() < deadline:
                time.sleep(0.1)
    finally:
        perc2.stop()
    assert summary["lockstep"]["releases"] >= len(recorded) and not summary["lockstep"]["dropped"], summary
    live = {d.image_seq: {b.block_id: (b.pose.position.x, b.pose.position.y, b.pose.position.z)
                          for b in d.detections} for d in dets}
    assert len(dets) == len(live)                      # one output per replayed image, none replayed twice
    common = sorted(set(live) & set(recorded))
    assert len(common) == len(recorded), (len(common), len(recorded))   # every recorded frame, none skipped
    same = 0
    for seq in common:
        if set(live[seq]) == set(recorded[seq]) and all(
                np.allclose(live[seq][b], recorded[seq][b], atol=2e-3) for b in recorded[seq]):
            same += 1
    print(f"lockstep re-run: {len(common)} of {len(recorded)} recorded frames, {same} with the recorded detections; "
          f"barrier {summary['lockstep']}")
    assert same >= 0.9 * len(common), (same, len(common))


@pytest.mark.parametrize("instance", [
    "tinyperc",
    pytest.param("perception", marks=[pytest.mark.slow]),
])
def test_replace_service_with_a_live_instance(bus: BusConfig, tmp_path: Path, instance: str) -> None:
    if instance == "perception":
        _replace_with_real_perception(bus, tmp_path)
        return
    out = tmp_path / "session.mcap"
    cell = bus.cell
    service = "perception"  # the tiny stand-in speaks perception's keys
    # 1. record a session: images in, the live service's detections out
    live1 = _start_tiny(bus, "live1")
    rec = start_proc("record", [*CLI, "record", "-o", str(out), "--time-source", "wall", "--no-foxglove"],
                     proc_env(bus))
    deadline = time.monotonic() + 20
    while '"msg": "recording"' not in rec.log():
        assert rec.alive() and time.monotonic() < deadline, rec.log()
        time.sleep(0.05)
    time.sleep(0.4)
    with Node("camera", bus, clock=False) as node:
        pub = node.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm="red")
        js = node.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm="red")
        time.sleep(0.3)
        for i in range(30):
            rng = np.random.default_rng(100 + i)
            pub.put(camera_pb2.CameraImage(encoding=camera_pb2.CameraImage.RGB8, width=80, height=60, step=240,
                                           data=rng.integers(0, 255, 80 * 60 * 3, dtype=np.uint8).tobytes()))
            js.put(robot_pb2.JointState(position=[i * 0.01] * 7))
            time.sleep(0.02)
        time.sleep(0.5)
    assert rec.stop() == 0
    live1.stop()
    from mcap_protobuf.decoder import DecoderFactory
    from mcap.reader import make_reader

    recorded: dict[int, tuple[float, float, float, str]] = {}
    with open(out, "rb") as fh:
        r = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _s, ch, _m, d in r.iter_decoded_messages(topics=[keys.DETECTIONS.expr(cell, arm="red")]):
            p = d.detections[0].pose.position
            recorded[d.image_seq] = (p.x, p.y, p.z, d.header.frame_id)
    assert len(recorded) == 30 and {v[3] for v in recorded.values()} == {"live1"}

    # 2. replay with the service replaced by a new live instance
    live2 = _start_tiny(bus, "live2")
    try:
        with Node("rx", bus, clock=False) as node:
            dets: list[perception_pb2.BlockDetections] = []
            node.subscribe(keys.DETECTIONS, perception_pb2.BlockDetections, lambda m: dets.append(m), arm="*")
            time.sleep(0.3)
            p = play(bus, out, "--rate", "1", "--replace", service)
            deadline = time.monotonic() + 5
            while len(dets) < 30 and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.3)
    finally:
        live2.stop()
    assert f'"replaced": ["{keys.DETECTIONS.expr(cell, arm="red")}"]' in p.log()
    assert {d.header.frame_id for d in dets} == {"live2"}        # none of the recorded outputs replayed
    live = {d.image_seq: d.detections[0].pose.position for d in dets}
    assert sorted(live) == sorted(recorded)
    for seq, (x, y, z, _) in recorded.items():
        q = live[seq]
        assert (q.x, q.y, q.z) == pytest.approx((x, y, z), abs=1e-9)


def test_lockstep_refuses_a_clock_of_its_own(bus: BusConfig, tmp_path: Path) -> None:
    """Under --lockstep the player sets bus time from the recorded stamps: --clock, --follow-clock and
    --loop would contradict it, and are refused with the reason before anything is published."""
    f = tmp_path / "a.mcap"
    make_recording(f, seconds=0.5)
    for flag in ("--clock", "--follow-clock", "--loop"):
        p = subprocess.run([*CLI, "play", str(f), "--no-progress", "--lockstep", "perception-red", flag],
                           env=proc_env(bus), capture_output=True, text=True, timeout=60)
        assert p.returncode == 2 and f"drop {flag}" in p.stderr, (flag, p.returncode, p.stderr[-2000:])
