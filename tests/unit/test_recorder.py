"""The recorder's parts that need no process: the writer's errors are pickbus and OS errors, the
header scan, sequence stats, the receive clock, and the Foxglove converters. The MCAP recorder as a
real `pickbus record` process behind a real router: tests/bus/test_recorder.py."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest

from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

from pickbus.bus.wire import read_header
from pickbus.errors import PickbusError
from pickbus.geometry import quat_from_matrix
from pickbus.mcap.seq_stats import SeqStats
from services.recorder.recv_clock import RecvClock
from pickbus.testing.traffic import make_frames
from pickbus.v1 import camera_pb2, common_pb2, match_pb2, perception_pb2, robot_pb2, sim_pb2
from pickbus.viz import foxglove as fg
from pickbus.world.config import default_world_path

WORLD = default_world_path()


def test_writer_errors_are_pickbus_errors_and_os_errors(tmp_path: Path) -> None:
    """Callers may catch either root: ``except PickbusError`` or ``except OSError`` (with errno)."""
    import errno

    from pickbus.mcap.writer import McapWriter, OutputError, OutputExists

    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"precious")
    with pytest.raises(PickbusError) as exc:
        McapWriter(existing)
    assert isinstance(exc.value, OutputExists) and isinstance(exc.value, OSError)
    assert exc.value.errno == errno.EEXIST and "refusing to overwrite" in str(exc.value)
    with pytest.raises(OSError) as os_exc:
        McapWriter(tmp_path / "missing" / "x.mcap")
    assert isinstance(os_exc.value, OutputError) and isinstance(os_exc.value, PickbusError)
    assert existing.read_bytes() == b"precious"


def test_header_scan_and_sequence_stats() -> None:
    m = camera_pb2.CameraImage(data=b"x" * 1000, width=3)
    m.header.seq, m.header.stamp_ns = 77, -5
    assert read_header(m.SerializeToString()) == (77, -5)
    assert read_header(b"\xff\xff") == (0, 0) and read_header(b"") == (0, 0)
    # a field before the header (any order is valid protobuf) is skipped, a truncated header is none
    data = m.SerializeToString()
    before = b"\x18\x03" + data  # field 3 (width, varint) = 3 first
    assert read_header(before) == (77, -5) and read_header(data[:4]) == (0, 0)
    s = SeqStats()
    for q in (1, 2, 5, 5, 3, 1, 2):
        s.update(q)
    assert (s.gaps, s.missing, s.duplicates, s.out_of_order, s.restarts) == (1, 2, 1, 1, 1)
    c = RecvClock("sim", max_extrapolate_ns=50_000_000)
    c.on_clock(1_000_000_000)
    a = c.now_ns()
    time.sleep(0.01)
    b = c.now_ns()
    assert 1_000_000_000 <= a < b <= 1_050_000_000
    c.on_clock(1_001_000_000)  # a tick behind the extrapolation: never backwards
    assert c.now_ns() >= b
    auto = RecvClock("auto")
    provisional = auto.now_ns()
    assert provisional < 0 and auto.mode == "pending"
    auto.on_clock(7_000)
    assert auto.mode == "sim" and auto.resolve(provisional) == 7_000 and auto.now_ns() >= 7_000
    walled = RecvClock("auto")
    p2 = walled.now_ns()
    assert walled.decide_wall("test") and walled.resolve(p2) == -p2 and walled.now_ns() >= -p2
    assert not RecvClock("sim").decide_wall("never")          # sim: only a clock decides
    for rtf in (float("inf"), float("nan"), -1.0, 1e300):    # a hostile tick's factor: extrapolated at 1
        hostile = RecvClock("sim")
        hostile.on_clock(2_000_000_000, rtf=rtf)
        time.sleep(0.002)
        assert 2_000_000_000 <= hostile.now_ns() <= 2_050_000_000, rtf


def test_foxglove_converters() -> None:
    import cv2

    frames = make_frames(1, 160, 96, noise=0)
    img = camera_pb2.CameraImage(encoding=camera_pb2.CameraImage.RGB8, width=160, height=96, step=480, data=frames[0])
    img.header.stamp_ns, img.header.frame_id = 2_500_000_000, "red/camera_optical"
    img.intrinsics.fx = img.intrinsics.fy = 100.0
    img.intrinsics.cx, img.intrinsics.cy = 80.0, 48.0
    img.extrinsics.pose.orientation.w = 1.0
    jpg = fg.image_message(img, "jpeg")
    assert isinstance(jpg, CompressedImage) and jpg.format == "jpeg" and jpg.timestamp.seconds == 2 and jpg.frame_id == "red/camera_optical"
    dec = cv2.imdecode(np.frombuffer(jpg.data, np.uint8), cv2.IMREAD_COLOR)
    assert dec is not None
    rgb = np.frombuffer(frames[0], np.uint8).reshape(96, 160, 3)
    assert dec.shape == (96, 160, 3) and np.abs(dec[..., ::-1].astype(int) - rgb).mean() < 8
    raw = fg.image_message(img, "raw")
    assert isinstance(raw, RawImage) and raw.encoding == "rgb8" and raw.data == frames[0]
    cal = fg.camera_calibration(img)
    assert cal is not None and list(cal.K) == [100, 0, 80, 0, 100, 48, 0, 0, 1]
    tf = fg.camera_transform(img, "red")
    assert tf is not None and tf.transforms[0].parent_frame_id == "red/tcp"

    world = fg.load_world(WORLD)
    js = robot_pb2.JointState(position=[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    js.header.frame_id = "blue/panda_link0"

    def fake_fk(q: np.ndarray) -> np.ndarray:
        T = np.tile(np.eye(4), (9, 1, 1))
        T[:, 2, 3] = np.arange(1, 10) * 0.1
        return T

    tfs = fg.arm_transforms(js, "blue", world, fake_fk)
    names = [t.child_frame_id for t in tfs.transforms]
    assert names[0] == "blue/panda_link0" and tfs.transforms[0].parent_frame_id == "world"
    assert tfs.transforms[0].translation.y == pytest.approx(0.99)
    assert names[1:] == [f"blue/{n}" for n in fg.LINK_FRAMES]
    assert tfs.transforms[-1].translation.z == pytest.approx(0.9)
    only_base = fg.arm_transforms(js, "blue", world, None)
    assert len(only_base.transforms) == 1
    real_fk = fg.default_fk()
    if real_fk is not None:  # the kinematics service's FK, when present
        full = fg.arm_transforms(js, "blue", world, real_fk)
        assert len(full.transforms) == 10 and all(math.isfinite(t.translation.z) for t in full.transforms)

    q = quat_from_matrix(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))
    assert q == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))

    truth = sim_pb2.SimTruth()
    for i, kind in enumerate((perception_pb2.STATIC, perception_pb2.DYNAMIC)):
        b = truth.blocks.add(block_id=f"b{i}", kind=kind)
        b.pose.position.z, b.pose.orientation.w = 0.2, 1.0
    sc = fg.truth_scene(truth, 0.05)
    assert [e.id for e in sc.entities] == ["truth/b0", "truth/b1"]
    assert sc.entities[0].cubes[0].size.x == 0.05 and sc.entities[1].cubes[0].color.b < 0.5
    assert [t.child_frame_id for t in fg.truth_transforms(truth).transforms] == ["truth/b0", "truth/b1"]

    score = match_pb2.MatchScore(match_time_s=150, duration_s=150, final=True)
    score.teams.add(team="red", score=40, static_stacked=4)
    assert "FINAL" in fg.score_log(score).message and "red=40" in fg.score_log(score).message
    st = common_pb2.ServiceStatus(service="gw", state=common_pb2.ServiceStatus.FAULT, last_error="boom")
    lg = fg.status_log(st, None)
    assert lg is not None and lg.level == lg.ERROR and fg.status_log(st, st) is None

    # the deriver decimates per key on bus time
    d = fg.FoxgloveDeriver(world, tf_hz=10.0, fk=fake_fk)
    key = "pickbus/c/robot/blue/joint_state"
    plans = [d.plan(key, "pickbus.v1.JointState", int(t * 1e6))[0] for t in range(0, 1000, 10)]
    assert sum(plans) == 10
    out = d.derive(key, "pickbus.v1.JointState", 0, js.SerializeToString())
    assert [t for t, _ in out] == ["foxglove/tf/robot/blue/joint_state"]


def test_the_channels_made_ahead_are_the_ones_derive_gives() -> None:
    """``FoxgloveDeriver.channels`` (what the live view makes before it serves) names the very topics
    and types ``derive`` then logs, so a prepared channel never gets another type's messages."""
    frames = make_frames(1, 64, 48, noise=0)
    img = camera_pb2.CameraImage(encoding=camera_pb2.CameraImage.RGB8, width=64, height=48, step=192, data=frames[0])
    img.header.frame_id = "blue/camera_optical"
    img.intrinsics.fx = img.intrinsics.fy = 50.0
    img.extrinsics.pose.orientation.w = 1.0
    js = robot_pb2.JointState(position=[0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.8])
    dets = perception_pb2.BlockDetections()
    dets.detections.add(block_id="static_blue_1").pose.orientation.w = 1.0
    score = match_pb2.MatchScore(match_time_s=1.0, duration_s=240.0)
    samples = [("pickbus/c/robot/blue/camera/image", img), ("pickbus/c/robot/blue/joint_state", js),
               ("pickbus/c/perception/blue/detections", dets), ("pickbus/c/referee/score", score)]
    d = fg.FoxgloveDeriver(fg.load_world(WORLD), image_format="jpeg")
    for key, msg in samples:
        type_name = msg.DESCRIPTOR.full_name
        derived = {(topic, m.DESCRIPTOR.full_name) for topic, m in d.derive(key, type_name, 0, msg.SerializeToString())}
        assert derived and derived == set(d.channels(key, type_name)), (key, derived, d.channels(key, type_name))
    # raw: the image's type waits for its first frame (a camera's JPEG passes through as CompressedImage)
    raw = fg.FoxgloveDeriver(None, image_format="raw")
    assert [t for t, _ in raw.channels("pickbus/c/robot/blue/camera/image", img.DESCRIPTOR.full_name)] == [
        "foxglove/calibration/robot/blue/camera/image", "foxglove/tf/robot/blue/camera/image"]
