"""Perception: detections from rendered sim images vs truth, any face up, joint state at the image
time, rejection of bad images (library and running service). The calibration file, the joint-state
history, the pose helpers and "perception never reads truth", no sim: tests/unit/test_perception.py."""

from __future__ import annotations

import math
import sys
import time
from typing import Any, Callable, Iterator

import cv2
import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node, Subscriber
from pickbus.bus.transforms import matrix_from_pose
from pickbus.errors import BusTimeout
from pickbus.geometry import grasp_yaw, up_face, yaw_error_mod90
from services.perception.detector import REJECT_REASONS, ImageRejected, Intrinsics, decode_image
from services.perception.service import PerceptionPipeline
from services.perception.state_buffer import JointStateBuffer
from pickbus.testing.procs import proc_env, start_proc
from pickbus.testing.sim_rig import SimRig, View
from pickbus.v1 import camera_pb2, common_pb2, perception_pb2, robot_pb2
from pickbus.world.config import WorldConfig, load_world
from pickbus.world.layout import quat_from_rpy

TEAM = "blue"


@pytest.fixture(scope="module")
def world() -> WorldConfig:
    return load_world()


def _image_msg(rgb: np.ndarray, K: Intrinsics, stamp_ns: int, seq: int = 0) -> camera_pb2.CameraImage:
    h, w = rgb.shape[:2]
    m = camera_pb2.CameraImage(width=w, height=h, step=w * 3, encoding=camera_pb2.CameraImage.RGB8,
                               data=np.ascontiguousarray(rgb).tobytes())
    m.header.stamp_ns = stamp_ns
    m.header.seq = seq
    m.intrinsics.CopyFrom(camera_pb2.CameraIntrinsics(width=K.width, height=K.height, fx=K.fx, fy=K.fy,
                                                      cx=K.cx, cy=K.cy))
    return m


def _spot_pose(rig: SimRig, world: WorldConfig, height: float = 0.30) -> np.ndarray:
    sp = world.world_to_base(TEAM, [*world.teams[TEAM].static_platform_xy, world.platform.top_z])
    return rig.tcp_pose(sp[0], sp[1], world.platform.top_z + world.blocks.edge / 2 + height, 0.0, True)


@pytest.fixture(scope="module")
def spot_view(world: WorldConfig) -> Iterator[tuple[SimRig, View]]:
    """Seed 0, the arm at the spotting pose above the blue static platform: one captured view."""
    rig = SimRig(world, 0, TEAM)
    assert rig.move(_spot_pose(rig, world))
    view = rig.capture("spot", "spot")
    yield rig, view
    rig.close()


# ----------------------------------------------------------------------------- accuracy vs truth


def _check_view(pipe: PerceptionPipeline, view: View, max_err_mm: float = 8.0) -> list[float]:
    res = pipe.process_grey(view.grey, view.K, view.q, view.stamp_ns)
    found = {b.block_id: b for b in res.blocks}
    assert view.visible, "the view should show some blocks"
    assert view.visible <= set(found), f"missed {view.visible - set(found)}"
    errs = []
    for bid in view.visible:
        b, T = found[bid], view.truth_base[bid]
        err = float(np.linalg.norm(b.position - T[:3, 3])) * 1e3
        errs.append(err)
        assert err < max_err_mm, f"{b.name}: {err:.2f} mm"
        assert math.degrees(yaw_error_mod90(b.T_base_block, T)) < 2.0
        assert b.up_face == up_face(T)
        assert b.kind == pipe.world.block(bid).kind
        assert 0.5 < b.confidence <= 1.0
    return errs


def test_detections_match_truth_spot_and_hover(world: WorldConfig, spot_view: tuple[SimRig, View]) -> None:
    rig, view = spot_view
    pipe = PerceptionPipeline(world, TEAM)
    errs = _check_view(pipe, view)
    assert len(errs) == 4  # the four blue static blocks, all from the spotting pose
    # hover 15 cm above one block (TCP straight above, yawed like a grasp), as a strategy does
    T = rig.truth_base()[4]
    assert rig.move(rig.tcp_pose(T[0, 3], T[1, 3], T[2, 3] + 0.15, grasp_yaw(T), False))
    hover = rig.capture("hover", "hover")
    assert 4 in hover.visible
    errs = _check_view(pipe, hover, max_err_mm=3.0)
    assert float(np.median(errs)) <= 3.0


def test_turntable_blocks_are_dynamic_by_location(world: WorldConfig) -> None:
    rig = SimRig(world, 2, TEAM)
    try:
        c = world.world_to_base(TEAM, [0.0, 0.0, world.turntable.top_z])
        T = rig.tcp_pose(c[0], c[1] + 0.24, world.turntable.top_z + 0.28, -math.pi / 2, True)
        assert rig.move(T)
        view = rig.capture("turntable", "turntable")
        pipe = PerceptionPipeline(world, TEAM)
        _check_view(pipe, view)
        # classification is by place, not id: the same block id is "static" on the platform
        fuser = pipe.fuser
        sp = world.world_to_base(TEAM, [*world.teams[TEAM].static_platform_xy, 0.225])
        assert fuser.kind_at(sp) == "static" and fuser.kind_at(c + [0.2, 0.1, 0.025]) == "dynamic"
    finally:
        rig.close()


def test_any_face_up_is_found_and_reported(world: WorldConfig) -> None:
    """Put the four blue static blocks down with four different faces up; each is found and its up face named."""
    rig = SimRig(world, 5, TEAM)
    try:
        cell = rig.cell
        rpys = [(0.0, -math.pi / 2, 0.4), (-math.pi / 2, 0.0, 1.1), (math.pi, 0.0, 2.0), (math.pi / 2, 0.0, 2.9)]
        sp = world.teams[TEAM].static_platform_xy
        g = world.blocks.static.grid_offset
        z = world.platform.top_z + world.blocks.edge / 2 + 0.0005
        expected = {}
        for k, (spec, rpy) in enumerate(zip([b for b in world.block_specs if b.team == TEAM], rpys)):
            adr = int(cell.index.block_qpos_adr[spec.block_id])
            cell.data.qpos[adr:adr + 3] = [sp[0] + (g if k % 2 else -g), sp[1] + (g if k // 2 else -g), z]
            cell.data.qpos[adr + 3:adr + 7] = quat_from_rpy(*rpy)
            dof = int(cell.index.block_dof_adr[spec.block_id])
            cell.data.qvel[dof:dof + 6] = 0.0
        cell.forward()   # wakes the blocks too
        assert rig.move(_spot_pose(rig, world))
        view = rig.capture("spot", "faces")
        for spec in (b for b in world.block_specs if b.team == TEAM):
            expected[spec.block_id] = up_face(view.truth_base[spec.block_id])
        assert sorted(expected.values()) == sorted(["+x", "-y", "-z", "+y"])
        pipe = PerceptionPipeline(world, TEAM)
        _check_view(pipe, view)
        res = pipe.process_grey(view.grey, view.K, view.q)
        got = {b.block_id: b.up_face for b in res.blocks}
        assert got == expected
    finally:
        rig.close()


def test_pose_uses_joint_state_at_image_time(world: WorldConfig) -> None:
    """Swing the arm while capturing: q interpolated at the image stamp gives the right pose, the
    latest q (50 ms later) does not."""
    rig = SimRig(world, 0, TEAM)
    try:
        assert rig.move(_spot_pose(rig, world))
        cell, arm = rig.cell, rig.arm
        q_goal = arm.q().copy()
        q_goal[0] += 0.5
        arm.set_position_target(q_goal)
        full = JointStateBuffer()
        sparse = JointStateBuffer()  # every 10th sample (20 ms apart): the image falls in between
        k = 0

        def record(n: int) -> None:
            nonlocal k
            for _ in range(n):
                cell.step(1)
                t = int(round(cell.time * 1e9))
                full.add(t, arm.q())
                if k % 10 == 0:
                    sparse.add(t, arm.q())
                k += 1

        record(65)  # 130 ms: the joint is moving fast
        stamp = int(round(cell.time * 1e9))
        dq = float(abs(arm.dq()[0]))
        view = rig.capture("spot", "moving")
        record(25)  # the arm goes on moving for 50 ms after the exposure
        assert dq > 0.5, f"joint 1 should swing fast, got {dq:.2f} rad/s"
        pipe = PerceptionPipeline(world, TEAM)
        msg = _image_msg(view.rgb, view.K, stamp)
        seen = sorted(view.visible)
        assert seen

        def err_mm(blocks: list[Any]) -> float:
            found = {b.block_id: b for b in blocks}
            return max(float(np.linalg.norm(found[i].position - view.truth_base[i][:3, 3])) * 1e3 for i in seen)

        at_image = pipe.process(msg, full)
        interp = pipe.process(msg, sparse)
        assert interp.interpolated
        latest = full.latest()
        assert latest is not None and latest[0] > stamp
        with_latest = pipe.process_grey(view.grey, view.K, latest[1], stamp)
        e_img, e_interp, e_latest = err_mm(at_image.blocks), err_mm(interp.blocks), err_mm(with_latest.blocks)
        assert e_img < 3.0 and e_interp < 4.0, (e_img, e_interp)
        assert e_latest > 10.0 and e_latest > 5 * e_img, (e_img, e_latest)
    finally:
        rig.close()


# ----------------------------------------------------------------------------- rejection (library)


def _good_msg(spot_view: tuple[SimRig, View]) -> camera_pb2.CameraImage:
    _, view = spot_view
    return _image_msg(view.rgb, view.K, 1_000_000_000)


def _bad_images(good: camera_pb2.CameraImage) -> dict[str, camera_pb2.CameraImage]:
    E = camera_pb2.CameraImage

    def spoilt(spoil: Callable[[camera_pb2.CameraImage], object]) -> camera_pb2.CameraImage:
        m = E()
        m.CopyFrom(good)
        spoil(m)
        return m

    def set_jpeg_garbage(m: camera_pb2.CameraImage) -> None:
        m.encoding, m.data = E.JPEG, b"\xff\xd8 this is not a jpeg" * 10

    out = {
        "empty": spoilt(lambda m: m.ClearField("data")),
        "decode_failed": spoilt(set_jpeg_garbage),
        "size_mismatch": spoilt(lambda m: setattr(m, "data", good.data[: len(good.data) // 2])),
        "missing_intrinsics": spoilt(lambda m: m.ClearField("intrinsics")),
        "bad_intrinsics": spoilt(lambda m: setattr(m.intrinsics, "fx", float("nan"))),
        "bad_encoding": spoilt(lambda m: setattr(m, "encoding", E.ENCODING_UNSPECIFIED)),
    }
    small = np.zeros((240, 320, 3), np.uint8)
    m = _image_msg(small, Intrinsics.from_hfov(320, 240, 78.0), good.header.stamp_ns)
    out["unexpected_size"] = m
    return out


def test_bad_images_rejected_with_reason(world: WorldConfig, spot_view: tuple[SimRig, View]) -> None:
    good = _good_msg(spot_view)
    size = (world.camera.width, world.camera.height)
    grey, K = decode_image(good, expected_size=size)
    assert grey.shape == (448, 800) and K.fx > 400
    bad = _bad_images(good)
    assert set(bad) == set(REJECT_REASONS)
    for reason, msg in bad.items():
        with pytest.raises(ImageRejected) as ei:
            decode_image(msg, expected_size=size)
        assert ei.value.code == reason, (reason, str(ei.value))
        assert ei.value.message
    # intrinsics from a calibration file replace missing ones; a size that disagrees with them is refused
    K2 = Intrinsics(800, 448, 612.0, 612.0, 406.0, 240.0)
    decode_image(bad["missing_intrinsics"], intrinsics=K2, expected_size=size)
    with pytest.raises(ImageRejected, match="size_mismatch"):
        decode_image(bad["unexpected_size"], intrinsics=K2)
    # JPEG and PNG decode too
    for ext, enc in ((".jpg", camera_pb2.CameraImage.JPEG), (".png", camera_pb2.CameraImage.PNG)):
        m = camera_pb2.CameraImage()
        m.CopyFrom(good)
        m.encoding, m.data = enc, cv2.imencode(ext, grey)[1].tobytes()
        assert decode_image(m)[0].shape == (448, 800)


def test_no_joint_state_is_a_rejection(world: WorldConfig, spot_view: tuple[SimRig, View]) -> None:
    pipe = PerceptionPipeline(world, TEAM)
    good = _good_msg(spot_view)
    with pytest.raises(ImageRejected, match="no_joint_state"):
        pipe.process(good, JointStateBuffer())
    old = JointStateBuffer()
    old.add(good.header.stamp_ns - 500_000_000, np.zeros(7))
    with pytest.raises(ImageRejected, match="joint_state_not_yet"):
        pipe.process(good, old)


# ----------------------------------------------------------------------------- the running service


def _status(sub: Subscriber[common_pb2.ServiceStatus], want: dict[str, int], timeout_s: float = 8.0) -> dict[str, int]:
    deadline = time.monotonic() + timeout_s
    counts: dict[str, int] = {}
    while time.monotonic() < deadline:
        m = sub.latest()
        if m is not None:
            counts = {c.name: c.value for c in m.counters}
            if all(counts.get(k, 0) >= v for k, v in want.items()):
                return counts
        time.sleep(0.1)
    raise AssertionError(f"status counters {counts} never reached {want}")


def test_service_end_to_end_and_survives_bad_images(bus: BusConfig, spot_view: tuple[SimRig, View],
                                                    world: WorldConfig) -> None:
    _, view = spot_view
    proc = start_proc("perception", [sys.executable, "-m", "services.perception.service", "--arm", TEAM,
                                     "--debug-rate", "100"], env=proc_env(bus))
    try:
        with Node("perception-test", bus, clock=False) as node:
            c = node.cell
            pub_img = node.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm=TEAM)
            pub_js = node.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm=TEAM)
            raw = node.session.declare_publisher(keys.CAMERA_IMAGE.expr(c, arm=TEAM))
            sub_det = node.subscribe(keys.DETECTIONS, perception_pb2.BlockDetections, arm=TEAM)
            sub_status = node.subscribe(keys.SERVICE_STATUS,
                                        common_pb2.ServiceStatus, service=f"perception-{TEAM}")
            from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

            sub_dbg = node.subscribe(keys.DEBUG_IMAGE, CompressedImage, arm=TEAM)
            deadline = time.monotonic() + 30
            while f"perception-{TEAM}" not in node.live_services(0.5):
                assert proc.alive(), proc.log()
                assert time.monotonic() < deadline, "service did not come up"
            stamp = 5_000_000_000

            def send_good(stamp_ns: int, seq: int) -> perception_pb2.BlockDetections:
                end = time.monotonic() + 10
                while time.monotonic() < end:
                    for dt in (-4_000_000, -2_000_000, 0, 2_000_000):  # until the service listens
                        js = robot_pb2.JointState(position=view.q.tolist())
                        js.header.stamp_ns = stamp_ns + dt
                        pub_js.put(js)
                    pub_img.put(_image_msg(view.rgb, view.K, stamp_ns, seq))
                    try:
                        while True:
                            d = sub_det.recv(timeout_s=1.0)
                            if d.header.stamp_ns == stamp_ns:
                                return d
                    except BusTimeout:
                        continue
                raise AssertionError(f"no detections for stamp {stamp_ns}\n{proc.log()[-3000:]}")

            det = send_good(stamp, 1)
            assert det.header.frame_id == f"{TEAM}/panda_link0"
            got = {d.block_id: d for d in det.detections}
            for bid in view.visible:
                name = world.block(bid).name
                assert name in got
                T = matrix_from_pose(got[name].pose)
                assert np.linalg.norm(T[:3, 3] - view.truth_base[bid][:3, 3]) < 0.008
                assert got[name].kind == perception_pb2.STATIC and got[name].image_stamp_ns == stamp
                assert got[name].up_face == up_face(view.truth_base[bid])
            dbg = sub_dbg.wait_latest(5.0)
            assert dbg.format == "jpeg" and cv2.imdecode(np.frombuffer(dbg.data, np.uint8), cv2.IMREAD_COLOR) is not None

            # garbage: every rejection reason, plus bytes that are not a CameraImage at all
            # each once the previous one was counted: the service keeps only the latest image when it
            # is behind, and a loaded machine (three test workers) once dropped one sent 0.15 s after another
            for i, (reason, msg) in enumerate(_bad_images(_good_msg(spot_view)).items()):
                msg.header.stamp_ns = stamp + (i + 1) * 10_000_000
                pub_img.put(msg)
                _status(sub_status, {f"rejected_{reason}": 1}, timeout_s=30.0)
            raw.put(b"\x00\x01garbage", encoding="application/protobuf;pickbus.v1.CameraImage")
            raw.put(b"not even protobuf", encoding="text/plain")
            # the two raw puts: bytes that do not decode as a CameraImage, and a foreign encoding
            want = {**{f"rejected_{r}": 1 for r in REJECT_REASONS}, "decode_error": 1, "bad_encoding": 1}
            counts = _status(sub_status, want, timeout_s=30.0)
            assert counts["rejected"] >= len(REJECT_REASONS)
            assert counts.get("decode_error", 0) + counts.get("bad_encoding", 0) >= 2
            last = sub_status.latest()
            assert last is not None and last.last_error
            assert proc.alive(), proc.log()
            # still serving after the garbage
            det2 = send_good(stamp + 1_000_000_000, 2)
            assert len(det2.detections) >= 4
            # predictions: unknown names and untracked blocks are refused with a reason
            q = keys.PREDICT
            r = node.query(q, perception_pb2.PredictRequest(block_id="no_such_block"), perception_pb2.PredictResponse,
                           arm=TEAM)
            assert not r.ok and "unknown block" in r.message
            r = node.query(q, perception_pb2.PredictRequest(block_id="dynamic_2"), perception_pb2.PredictResponse,
                           arm=TEAM)
            assert not r.ok and "not tracked" in r.message
    finally:
        assert proc.stop() == 0, proc.log()
