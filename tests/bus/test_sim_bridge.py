"""The sim bridge as a separate process, driven over the bus like a real robot (issue: foundation).

The sim runs as `pickbus sim` in its own process; this test process is another bus client. Ground
truth is read from `sim/truth` here, which only tests and the referee may do.
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Callable, Iterator

import cv2
import numpy as np
import pytest
import zenoh

from pickbus.bus import keys
from pickbus.bus.codec import encoding_for
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.v1 import camera_pb2, common_pb2, robot_pb2, sim_pb2
from pickbus.world.config import load_world
from pickbus.kin.ik import make_solver
from pickbus.geometry import wrap_grasp_yaw
from pickbus.kin.poses import top_down_pose
from pickbus.testing.arm_client import ArmClient
from pickbus.testing.procs import Proc, proc_env, start_proc

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

ARM = "blue"
WORLD = load_world()
NEUTRAL = np.asarray(WORLD.panda.neutral)
LOWER = np.asarray(WORLD.panda.joint_lower)
UPPER = np.asarray(WORLD.panda.joint_upper)
R = robot_pb2


class Client(ArmClient):
    """A test's view of the sim's arm over the bus (:class:`~pickbus.testing.arm_client.ArmClient`)."""

    def __init__(self, node: Node) -> None:
        super().__init__(node, ARM)
        assert self.truth is not None
        self.truth_sub = self.truth


@pytest.fixture(scope="module")
def sim(router: str) -> Iterator[tuple[BusConfig, Proc]]:
    bus = BusConfig(cell="simtest", connect=(router,))
    proc = start_proc("sim", [sys.executable, "-m", "pickbus.cli.main", "sim", "--teams", ARM, "--seed", "3",
                              "--speed", "max"], env=proc_env(bus))
    with Node("probe", bus) as probe:
        sub = probe.subscribe(keys.JOINT_STATE, R.JointState, arm=ARM)
        try:
            sub.recv(timeout_s=60.0)
        except Exception:
            proc.stop()
            raise AssertionError("sim did not start:\n" + proc.log()[-3000:])
    yield bus, proc
    rc = proc.stop()
    assert rc == 0, "sim did not shut down cleanly on SIGTERM:\n" + proc.log()[-3000:]


@pytest.fixture(scope="module")
def client(sim: tuple[BusConfig, Proc]) -> Iterator[Client]:
    with Node("test-client", sim[0]) as node:
        cl = Client(node)
        time.sleep(0.5)
        yield cl


def test_joint_target_round_trip(client: Client) -> None:
    goal = NEUTRAL + np.array([0.3, 0.2, -0.2, 0.3, 0.2, -0.3, 0.4])
    js = client.move(goal)
    assert np.max(np.abs(np.asarray(js.position) - goal)) < 3e-3
    assert len(js.position) == 7 and js.header.stamp_ns > 0
    client.move(NEUTRAL)


def test_grasp_cube_and_lift(client: Client) -> None:
    truth = client.truth_sub.wait_latest(10.0)
    blk = next(b for b in truth.blocks if b.team == ARM and b.kind == 1)
    T_world_block = matrix_from_pose(blk.pose)
    T_world_base = WORLD.T_world_base(ARM)
    T_base_block = np.linalg.inv(T_world_base) @ T_world_block
    # grasp across the two horizontal block axes: yaw of the horizontal axis most aligned with x/y
    Rb = T_base_block[:3, :3]
    horiz = [Rb[:, i] for i in range(3) if abs(Rb[2, i]) < 0.5]
    yaw = wrap_grasp_yaw(float(np.arctan2(horiz[0][1], horiz[0][0])))
    p = T_base_block[:3, 3]
    ik = make_solver("production")
    q = client.q()
    hover = ik.solve(top_down_pose(p[0], p[1], p[2] + 0.15, yaw), q)
    assert hover.ok, hover.message
    client.gripper(R.GripperCommand.MOVE, 0.08)
    client.move(hover.q)
    down = ik.solve(top_down_pose(p[0], p[1], p[2], yaw), hover.q)
    assert down.ok, down.message
    client.move(down.q)
    gs = client.gripper(R.GripperCommand.GRASP, WORLD.blocks.edge)
    assert gs.is_grasped, f"not grasped, width {gs.width:.4f}"
    z0 = blk.pose.position.z
    lift = ik.solve(top_down_pose(p[0], p[1], p[2] + 0.10, yaw), down.q)
    client.move(lift.q)
    time.sleep(0.3)
    after = client.truth_sub.wait_latest(10.0, lambda t: t.header.stamp_ns > client.js.wait_latest(1).header.stamp_ns - 5e7)
    b2 = next(b for b in after.blocks if b.block_id == blk.block_id)
    assert b2.pose.position.z - z0 == pytest.approx(0.10, abs=0.01), "cube did not rise with the hand"
    assert client.gs.wait_latest(2.0).is_grasped
    # put it back down and let go
    client.move(down.q)
    client.gripper(R.GripperCommand.MOVE, 0.08)
    client.move(hover.q)


def test_camera_rate_resolution_and_tags(client: Client) -> None:
    plat = WORLD.world_to_base(ARM, [*WORLD.teams[ARM].static_platform_xy, WORLD.platform.top_z])
    ik = make_solver("production")
    # camera 5 cm off the TCP: put the TCP so the camera looks down at the platform from ~0.4 m
    view = ik.solve(top_down_pose(plat[0] - 0.05, plat[1], plat[2] + 0.45, 0.0), client.q())
    assert view.ok, view.message
    client.move(view.q)
    client.cam.drain()
    frames = [client.cam.recv(timeout_s=30.0) for _ in range(31)]
    stamps = np.array([f.header.stamp_ns for f in frames]) * 1e-9
    rate = (len(stamps) - 1) / (stamps[-1] - stamps[0])
    assert rate == pytest.approx(WORLD.camera.rate_hz, rel=0.05)
    f = frames[-1]
    assert (f.width, f.height, f.encoding) == (800, 448, camera_pb2.CameraImage.RGB8)
    assert f.intrinsics.fx == pytest.approx(494, abs=2)
    img = np.frombuffer(f.data, np.uint8).reshape(f.height, f.width, 3)
    det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11))
    _, ids, _ = det.detectMarkers(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY))
    assert ids is not None and len(ids) >= 1, "no AprilTag visible from above the static platform"
    assert set(int(i) for i in ids.ravel()) <= set(WORLD.face_tags(WORLD.block_specs[4].block_id)) | set(range(0, 48))
    client.move(NEUTRAL)


def test_bad_input_is_refused_and_counted(client: Client) -> None:
    node, c = client.node, client.node.cell
    k_target = keys.key("joint_target", c, arm=ARM)
    k_grip = keys.key("gripper_command", c, arm=ARM)
    before = {x.name: x.value for x in client.status.wait_latest(5.0).counters}
    node.session.put(k_target, b"\x08\xff\xff garbage", encoding=encoding_for(R.JointTarget))
    node.session.put(k_target, R.GripperCommand(width=0.01).SerializeToString(), encoding=encoding_for(R.GripperCommand))
    node.session.put(k_grip, b"not protobuf at all")
    target_cases = {
        "nan": (R.JointTarget(command_id=1, position=[float("nan")] + [0.0] * 6), R.NOT_FINITE),
        "limit": (R.JointTarget(command_id=2, position=list(UPPER + 0.5)), R.POSITION_LIMIT),
        "dof": (R.JointTarget(command_id=3, position=[0.0] * 5), R.WRONG_DOF),
    }
    grip_case = (R.GripperCommand(command_id=4, mode=R.GripperCommand.MOVE, width=0.5, speed=0.1), R.GRIPPER_RANGE)
    client.pub_target.put(target_cases["nan"][0])
    client.pub_target.put(target_cases["limit"][0])
    client.pub_target.put(target_cases["dof"][0])
    client.pub_grip.put(grip_case[0])
    q = client.q()
    fast = R.JointTrajectory(command_id=5)
    fast.points.add(position=list(q), time_from_start_s=0.0)
    fast.points.add(position=list(np.clip(q + 1.0, LOWER, UPPER)), time_from_start_s=0.05)
    client.pub_traj.put(fast)
    far = R.JointTrajectory(command_id=6)
    far.points.add(position=list(np.clip(q + 0.5, LOWER, UPPER)), time_from_start_s=0.0)
    far.points.add(position=list(q), time_from_start_s=2.0)
    client.pub_traj.put(far)
    for cid, guard in ((7, R.ContactGuard(force_threshold_n=float("nan"))),   # a guard the bridge cannot take
                       (8, R.ContactGuard(lag_threshold_m=-0.01)), (9, R.ContactGuard())):
        guarded = R.JointTrajectory(command_id=cid, guard=guard)
        guarded.points.add(position=list(q), time_from_start_s=0.5)
        client.pub_traj.put(guarded)
    for cid, code in [(1, R.NOT_FINITE), (2, R.POSITION_LIMIT), (3, R.WRONG_DOF), (4, R.GRIPPER_RANGE),
                      (5, R.VELOCITY_LIMIT), (6, R.START_TOO_FAR), (7, R.GUARD_RANGE), (8, R.GUARD_RANGE),
                      (9, R.GUARD_RANGE)]:
        r = client.result(cid)
        assert not r.accepted and r.code == code, (cid, R.RefusalCode.Name(r.code), r.message)
        assert r.message
    # counters in the bridge's status, and the arm never left its limits or moved
    time.sleep(1.5)
    after = {x.name: x.value for x in client.status.wait_latest(5.0).counters}
    assert after.get("decode_error", 0) > before.get("decode_error", 0)
    assert after.get("wrong_type", 0) > before.get("wrong_type", 0)
    assert after.get("bad_encoding", 0) > before.get("bad_encoding", 0)
    assert after.get("refused", 0) - before.get("refused", 0) >= 9
    q_after = client.q()
    assert np.all(q_after >= LOWER - 1e-3) and np.all(q_after <= UPPER + 1e-3)
    assert np.max(np.abs(q_after - q)) < 0.01
    # still alive and accepting good commands
    client.move(NEUTRAL)


def test_trajectory_preempted_and_stopped(client: Client) -> None:
    q0 = client.q()
    traj = R.JointTrajectory(command_id=77)
    traj.points.add(position=list(q0), time_from_start_s=0.0)
    traj.points.add(position=list(q0 + np.array([0.6, 0, 0, 0, 0, 0, 0])), time_from_start_s=3.0)
    client.pub_traj.put(traj)
    assert client.result(77).accepted
    client.ms.wait_latest(10.0, lambda m: m.command_id == 77 and m.progress > 0.2)
    client.pub_stop.put(R.StopCommand(command_id=78))
    assert client.result(78).accepted
    client.ms.wait_latest(10.0, lambda m: m.command_id == 78 and m.phase == R.MotionState.STOPPED)
    q_stop = client.q()
    assert 0.05 < q_stop[0] - q0[0] < 0.6  # stopped part-way
    client.move(NEUTRAL)


def _joint_state_gaps(client: Client, send: Callable[[], object], watch_s: float) -> float:
    """Largest wall gap (s) between joint states received while ``send`` runs and ``watch_s`` after it."""
    arrivals: list[float] = []
    stop = threading.Event()

    def watch() -> None:
        while not stop.is_set():
            try:
                client.js.recv(timeout_s=0.5)
            except Exception:
                continue
            arrivals.append(time.monotonic())

    t = threading.Thread(target=watch, daemon=True)
    t.start()
    time.sleep(0.3)
    send()
    time.sleep(watch_s)
    stop.set()
    t.join()
    return max(b - a for a, b in zip(arrivals, arrivals[1:]))


@pytest.mark.realtime  # asserts wall-clock gaps of a sim at --speed max: the realtime pass, without other tests
def test_huge_trajectory_refused_and_checks_never_stall_the_loop(client: Client) -> None:
    """Beyond MAX_TRAJECTORY_POINTS a trajectory is refused TOO_LARGE with a reason; one at the bound is
    checked off the control loop: the joint-state stream (and with it the loop) keeps going meanwhile."""
    from bridge.limits import MAX_TRAJECTORY_POINTS

    q0 = client.q()

    def trajectory(cid: int, n: int) -> R.JointTrajectory:
        tr = R.JointTrajectory(command_id=cid)
        for i in range(n):  # a smooth 0.2 rad swing of joint 1 (cosine ramp), one point a millisecond
            ramp = 0.5 * (1.0 - np.cos(np.pi * i / (n - 1)))
            tr.points.add(position=list(q0 + np.array([0.2, 0, 0, 0, 0, 0, 0]) * ramp), time_from_start_s=i * 1e-3)
        return tr

    def serialized(tr: R.JointTrajectory) -> Callable[[], object]:
        """A send of ``tr``, serialized now: this process's own megabytes of serializing (its GIL held)
        stay outside the watched window, which is about the sim's loop."""
        tr.header.stamp_ns = client.node.clock.now_ns()
        data = tr.SerializeToString()
        return lambda: client.node.session.put(client.pub_traj.key, data, encoding=encoding_for(R.JointTrajectory),
                                               congestion_control=zenoh.CongestionControl.BLOCK)

    huge = trajectory(301, 100_000)
    gap = _joint_state_gaps(client, serialized(huge), 1.0)
    r = client.result(301)
    assert not r.accepted and r.code == R.TOO_LARGE and str(MAX_TRAJECTORY_POINTS) in r.message
    assert gap < 0.5, f"joint state stalled {gap:.2f} s while a 100,000-point trajectory was refused"
    big = trajectory(302, MAX_TRAJECTORY_POINTS)
    gap = _joint_state_gaps(client, serialized(big), 1.5)
    assert client.result(302).accepted
    assert gap < 0.5, f"joint state stalled {gap:.2f} s while a {MAX_TRAJECTORY_POINTS}-point trajectory was checked"
    client.ms.wait_latest(30.0, lambda m: m.command_id == 302 and m.phase == R.MotionState.MOVING)
    client.pub_stop.put(R.StopCommand(command_id=303))
    assert client.result(303).accepted
    client.move(NEUTRAL)


def test_stream_follows_the_latest_target_and_brakes_when_targets_stop(router: str) -> None:
    """joint_stream: velocity targets move the arm, the first is answered; with no fresh target for
    100 ms the arm brakes by itself (STOPPED, counted stream_watchdog) part-way along."""
    bus = BusConfig(cell="streamtest", connect=(router,))
    sim = start_proc("sim-stream", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "1"],
                     env=proc_env(bus))
    try:
        with Node("streamer", bus) as node:
            ms = node.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=4, arm=ARM)
            js = node.subscribe(keys.JOINT_STATE, R.JointState, queue_size=4, arm=ARM)
            res = node.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=64, arm=ARM)
            st = node.subscribe(keys.ROBOT_STATUS, common_pb2.ServiceStatus, queue_size=2, arm=ARM)
            pub = node.publisher(keys.JOINT_STREAM, R.JointStreamTarget, arm=ARM)
            q0 = np.asarray(js.recv(timeout_s=60.0).position)
            time.sleep(0.5)
            bad = R.JointStreamTarget(command_id=40, velocity=[5.0] + [0.0] * 6)
            pub.put(bad)
            r = res.recv(timeout_s=10.0)
            assert r.command_id == 40 and not r.accepted and r.code == R.VELOCITY_LIMIT
            end = time.monotonic() + 1.0
            while time.monotonic() < end:  # 50 Hz wall, well inside the 100 ms watchdog at real-time pace
                pub.put(R.JointStreamTarget(command_id=41, velocity=[0.3] + [0.0] * 6))
                time.sleep(0.02)
            moving = np.asarray(js.wait_latest(2.0).position)
            assert moving[0] - q0[0] > 0.1, "the streamed velocity moves the arm"
            first = res.recv(timeout_s=10.0)
            assert first.command_id == 41 and first.accepted
            stopped = ms.wait_latest(10.0, lambda m: m.command_id == 41 and m.phase == R.MotionState.STOPPED)
            assert stopped
            q_stop = np.asarray(js.wait_latest(2.0).position)
            assert q_stop[0] - moving[0] < 0.1, "it braked soon after the last target, not kept going"
            with pytest.raises(Exception):
                res.recv(timeout_s=0.5)  # later targets of one stream are not answered one by one
            time.sleep(1.2)
            counters = {x.name: x.value for x in st.wait_latest(5.0).counters}
            assert counters.get("stream_watchdog", 0) >= 1
            assert counters.get("stream_targets", 0) >= 10
    finally:
        rc = sim.stop()
        assert rc == 0, sim.log()[-3000:]


def test_same_seed_same_world_over_the_bus(router: str) -> None:
    """Two sim processes with one seed place every block identically; another seed differs."""
    poses: dict[str, dict[str, tuple[float, ...]]] = {}
    procs = []
    cells = {"seedA1": 11, "seedA2": 11, "seedB": 12}
    try:
        for cell, seed in cells.items():
            bus = BusConfig(cell=cell, connect=(router,))
            procs.append(start_proc(cell, [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--seed",
                                           str(seed), "--speed", "max", "--wait-for", "probe-" + cell],
                                    env=proc_env(bus)))
        for cell in cells:
            bus = BusConfig(cell=cell, connect=(router,))
            with Node("truth-reader", bus, liveliness=False) as node:
                sub = node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth)
                time.sleep(0.3)
                with Node("probe-" + cell, bus):  # its token starts sim time: the subscriber is already there
                    t = sub.recv(timeout_s=60.0)
                assert t.header.stamp_ns == 0, "the first truth is the initial world"
                poses[cell] = {b.block_id: (b.pose.position.x, b.pose.position.y, b.pose.position.z,
                                            b.pose.orientation.w, b.pose.orientation.x, b.pose.orientation.y,
                                            b.pose.orientation.z) for b in t.blocks}
    finally:
        for p in procs:
            p.stop()
    assert len(poses["seedA1"]) == 16
    assert poses["seedA1"] == poses["seedA2"]
    assert poses["seedA1"] != poses["seedB"]


def test_losing_the_lease_stops_the_arm(router: str) -> None:
    """The arm brakes when the service holding its lease (a liveliness token) disappears."""
    bus = BusConfig(cell="leasetest", connect=(router,))
    sim = start_proc("sim-lease", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "1",
                                   "--lease", "ctl-{arm}"], env=proc_env(bus))
    try:
        with Node("observer", bus) as obs:
            ms = obs.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=4, arm=ARM)
            js = obs.subscribe(keys.JOINT_STATE, R.JointState, queue_size=4, arm=ARM)
            q0 = np.asarray(js.recv(timeout_s=60.0).position)
            ctl = Node(f"ctl-{ARM}", bus)
            res = ctl.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=8, arm=ARM)
            traj = R.JointTrajectory(command_id=900)
            traj.points.add(position=list(q0), time_from_start_s=0.0)
            traj.points.add(position=list(q0 + np.array([1.0, 0, 0, 0, 0, 0, 0])), time_from_start_s=6.0)
            ctl.publisher(keys.JOINT_TRAJECTORY, R.JointTrajectory, arm=ARM).put(traj)
            assert res.recv(timeout_s=10.0).accepted
            ms.wait_latest(10.0, lambda m: m.command_id == 900 and m.progress > 0.1)
            ctl.close()  # the controller "crashes": its token vanishes
            stopped = ms.wait_latest(10.0, lambda m: m.phase == R.MotionState.STOPPED)
            assert stopped.command_id == 0
            q_stop = np.asarray(js.wait_latest(2.0).position)
            assert 0.05 < q_stop[0] - q0[0] < 0.9, "the arm neither kept going nor jumped"
    finally:
        assert sim.stop() == 0


def _sim_counters(node: Node, timeout_s: float = 10.0) -> dict[str, int]:
    st = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, queue_size=2, service="sim")
    return {x.name: x.value for x in st.recv(timeout_s=timeout_s).counters}


def test_unwatched_camera_is_not_rendered_and_pacing_waits_for_perception(router: str) -> None:
    """No subscriber on a camera: no frame is rendered (counted). With ``--pace perception`` a slow
    consumer that answers every frame with detections gets every frame (sim time waits for it),
    and when it stops answering the sim does not hang (timeouts, then it stops waiting)."""
    from pickbus.v1 import perception_pb2

    bus = BusConfig(cell="pacetest", connect=(router,))
    sim = start_proc("sim-pace", [sys.executable, "-m", "pickbus.cli.main", "sim", "--speed", "max",
                                  "--pace", "perception", "--pace-timeout", "0.2"], env=proc_env(bus))
    try:
        with Node("slow-perception", bus) as node:
            clock = node.subscribe(keys.CLOCK, common_pb2.Clock, queue_size=2)
            clock.recv(timeout_s=60.0)
            c0 = _sim_counters(node)
            time.sleep(1.0)
            assert _sim_counters(node).get("camera_unwatched", 0) > c0.get("camera_unwatched", 0), \
                "frames nobody subscribes to are skipped and counted"
            det = node.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=ARM)
            frames: list[int] = []
            answer = [True]
            done = threading.Event()
            # like the perception service: a latest-wins queue of one, drained by a worker thread
            images = node.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage,
                                    queue_size=1, arm=ARM)

            def worker() -> None:
                while not done.is_set():
                    try:
                        m = images.recv(timeout_s=0.5)
                    except Exception:
                        continue
                    frames.append(int(m.header.stamp_ns))
                    if answer[0]:
                        time.sleep(0.15)  # a slow perception: < 7 frames/s of wall time
                        det.put(perception_pb2.BlockDetections(header=common_pb2.Header(stamp_ns=m.header.stamp_ns)))

            th = threading.Thread(target=worker, daemon=True)
            th.start()
            deadline = time.monotonic() + 30.0  # ~20 frames in 3 s on an idle machine; wait for 10
            while len(frames) < 10 and time.monotonic() < deadline:
                time.sleep(0.1)
            paced = sorted(frames)
            assert len(paced) >= 8
            period_ns = 1e9 / WORLD.camera.rate_hz
            gaps = np.diff(paced[2:]) / period_ns  # after the first detection pacing is on
            assert np.all(gaps < 1.5), f"a frame was dropped while pacing: gaps {gaps.max():.1f} periods"
            answer[0] = False  # perception stops answering: the sim must go on
            n = len(frames)
            time.sleep(3.0)
            c = _sim_counters(node)
            assert c.get("pace_timeouts", 0) >= 1
            assert len(frames) > n + 20, "the sim kept running without perception's answers"
            done.set()
            th.join(timeout=5.0)
    finally:
        assert sim.stop() == 0
