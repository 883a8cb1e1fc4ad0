"""``pickbus camera``: a real camera's images from OpenCV VideoCapture, found by perception unchanged.

The video is written from a short sim run (seed 0, the arm at the spotting pose above the blue
static platform), with a known lens distortion applied to the frames and written into the
calibration file, so perception only finds the blocks where they are if the camera carries the
calibration's intrinsics and distortion. A joint-state publisher stands in for the gateway: wall
stamps, the bus clock of a real cell, the clock the camera stamps its images with.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.errors import BusTimeout
from pickbus.testing.procs import proc_env, start_proc
from pickbus.testing.sim_rig import SimRig, View
from pickbus.v1 import camera_pb2, common_pb2, perception_pb2, robot_pb2
from pickbus.world.config import WorldConfig, load_world

TEAM = "blue"
DIST = (-0.12, 0.03, 0.0005, -0.0005, 0.0)   # k1 k2 p1 p2 k3 applied to the frames


@pytest.fixture(scope="module")
def world() -> WorldConfig:
    return load_world()


@pytest.fixture(scope="module")
def view(world: WorldConfig) -> Iterator[View]:
    rig = SimRig(world, 0, TEAM)
    try:
        sp = world.world_to_base(TEAM, [*world.teams[TEAM].static_platform_xy, world.platform.top_z])
        assert rig.move(rig.tcp_pose(sp[0], sp[1], world.platform.top_z + world.blocks.edge / 2 + 0.30, 0.0, True))
        v = rig.capture("spot", "spot")
        assert len(v.visible) == 4
        yield v
    finally:
        rig.close()


def _distort(rgb: np.ndarray, K: np.ndarray, dist: tuple[float, ...]) -> np.ndarray:
    """The image a lens with ``dist`` would have taken: each distorted pixel samples the ideal one."""
    h, w = rgb.shape[:2]
    uv = np.stack(np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)), -1).reshape(-1, 1, 2)
    ideal = cv2.undistortPoints(uv, K, np.asarray(dist), None, K).reshape(h, w, 2)
    return np.asarray(cv2.remap(rgb, ideal[..., 0], ideal[..., 1], cv2.INTER_LINEAR), dtype=np.uint8)


def _write_video(path: Path, rgb: np.ndarray, frames: int, fps: float = 10.0) -> None:
    h, w = rgb.shape[:2]
    out = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (w, h))
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    for _ in range(frames):
        out.write(bgr)
    out.release()


@pytest.fixture(scope="module")
def recording(view: View, world: WorldConfig, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(video.mp4, calibration.yaml): the distorted sim frames and the camera's calibration."""
    d = tmp_path_factory.mktemp("camera")
    K = np.array([[view.K.fx, 0, view.K.cx], [0, view.K.fy, view.K.cy], [0, 0, 1]])
    _write_video(d / "spot.mp4", _distort(view.rgb, K, DIST), frames=20)
    T = world.T_ee_camera
    cal = d / "calibration.yaml"
    cal.write_text(f"width: {view.K.width}\nheight: {view.K.height}\ncamera_matrix: {K.tolist()}\n"
                   f"dist_coeffs: {list(DIST)}\nT_ee_camera: {np.asarray(T).tolist()}\n")
    return d / "spot.mp4", cal


def _publish_joint_states(node: Node, q: np.ndarray, stop: threading.Event) -> None:
    """The gateway's part: the arm's joint state at 200 Hz, wall-clock stamps (the bus clock here)."""
    pub = node.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm=TEAM)
    while not stop.is_set():
        pub.put(robot_pb2.JointState(position=q.tolist(), velocity=[0.0] * 7))
        time.sleep(0.005)


def test_perception_finds_the_blocks_in_what_the_camera_publishes(router: str, view: View, world: WorldConfig,
                                                                  recording: tuple[Path, Path]) -> None:
    video, cal = recording
    bus = BusConfig(cell="camtest", connect=(router,))
    env = proc_env(bus)
    stop = threading.Event()
    with Node("camera-test", bus, clock=False) as node:
        js = threading.Thread(target=_publish_joint_states, args=(node, view.q, stop), daemon=True)
        js.start()
        sub_img = node.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage, queue_size=4, arm=TEAM)
        sub_det = node.subscribe(keys.DETECTIONS, perception_pb2.BlockDetections, queue_size=64, arm=TEAM)
        sub_st = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service=f"camera-{TEAM}")
        perc = start_proc("perception", [sys.executable, "-m", "pickbus.cli.main", "perception", "--arm", TEAM,
                                         "--debug-rate", "0"], env=env)
        cam = start_proc("camera", [sys.executable, "-m", "pickbus.cli.main", "camera", "--source", str(video),
                                    "--calibration", str(cal), "--arm", TEAM, "--loop"], env=env)
        try:
            img = sub_img.wait_latest(60.0)
            assert (img.width, img.height, img.encoding) == (800, 448, camera_pb2.CameraImage.RGB8)
            k = img.intrinsics
            assert (k.fx, k.fy, k.cx, k.cy) == (view.K.fx, view.K.fy, view.K.cx, view.K.cy)
            assert np.allclose(list(k.distortion), DIST)
            assert img.header.frame_id == f"{TEAM}/camera" and img.extrinsics.parent_frame_id == f"{TEAM}/tcp"
            assert np.allclose(matrix_from_pose(img.extrinsics.pose), world.T_ee_camera, atol=1e-9)
            assert abs(img.header.stamp_ns - time.time_ns()) < 2e9, "stamped on the bus clock (wall time)"
            found: dict[str, float] = {}
            names = {b.name: b.block_id for b in world.block_specs}
            deadline = time.monotonic() + 90.0
            while len(found) < 4 and time.monotonic() < deadline:
                try:
                    det = sub_det.recv(timeout_s=2.0)
                except BusTimeout:
                    assert perc.alive() and cam.alive(), perc.log()[-2000:] + cam.log()[-2000:]
                    continue
                for d in det.detections:
                    bid = names[d.block_id]
                    err = float(np.linalg.norm(matrix_from_pose(d.pose)[:3, 3] - view.truth_base[bid][:3, 3]))
                    if bid in view.visible and err < 0.004:  # 6-9 mm if the distortion were ignored
                        found[d.block_id] = err
            assert len(found) == 4, f"perception found {found} of the 4 static blocks\n{perc.log()[-3000:]}"
            print("block errors mm:", {n: round(e * 1e3, 2) for n, e in found.items()})
            st = sub_st.wait_latest(10.0, lambda m: m.phase == "streaming" and any(
                c.name == "frames" and c.value > 0 for c in m.counters))
            counts = {c.name: c.value for c in st.counters}
            assert st.state == common_pb2.ServiceStatus.RUNNING
            assert counts.get("size_mismatch", 0) == 0
            assert f"camera-{TEAM}" in node.live_services(1.0)
        finally:
            stop.set()
            rc_cam = cam.stop()
            rc_perc = perc.stop()
        assert rc_cam == 0, "the camera stops cleanly on SIGTERM:\n" + cam.log()[-3000:]
        assert rc_perc == 0
        assert "streaming -> stopped" in cam.log()


def test_bad_input_is_a_clear_error_and_a_file_ends_cleanly(router: str, view: View, tmp_path: Path,
                                                            recording: tuple[Path, Path]) -> None:
    video, cal = recording
    env = proc_env(BusConfig(cell="camtest2", connect=(router,)))
    base = [sys.executable, "-m", "pickbus.cli.main", "camera"]
    missing = start_proc("cam-missing", base + ["--source", str(tmp_path / "none.mp4"), "--calibration", str(cal)],
                         env=env)
    assert missing.popen.wait(60) != 0 and "does not exist" in missing.log()
    badcal = tmp_path / "bad.yaml"
    badcal.write_text("width: 800\nheight: 448\ncamera_matrix: [[1, 2], [3, 4]]\n")
    bad = start_proc("cam-badcal", base + ["--source", str(video), "--calibration", str(badcal)], env=env)
    assert bad.popen.wait(60) != 0 and "camera_matrix must be 3x3" in bad.log()
    small = tmp_path / "small.mp4"   # a frame size the calibration does not describe: never published
    _write_video(small, cv2.resize(view.rgb, (640, 360)), frames=3)
    short = start_proc("cam-short", base + ["--source", str(small), "--calibration", str(cal), "--fps", "30"],
                       env=env)
    assert short.popen.wait(60) == 0, short.log()[-3000:]
    log = short.log()
    assert "streaming -> ended (end of" in log and "frame size differs from the calibration" in log
