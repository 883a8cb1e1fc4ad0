"""Sim realism (``pickbus sim --realism``): each effect is in what the services receive, and absent
with ``off``.

Over the bus, from a real sim process per level: a static scene's frames differ by sensor noise
(typical) or not at all (off); the published intrinsics carry the lens distortion; frames arrive
30-80 ms of sim time after their exposure stamp (measured against the sim clock); JPEG at webcam
quality; joint readings jitter. In process, on the physics: block friction and mass vary within
+-20 %, the turntable drifts by <= 3 %. In process, no physics (tests/unit/test_realism.py): a
straight edge comes out curved by the distortion and straight again once undistorted with the
published coefficients; the dropped-frame rate and the in-order delivery; ``off`` changes nothing.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time

import cv2
import numpy as np
import pytest

from bridge.sim.physics import SimCell
from bridge.sim.realism.sim import SimRealism
from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.testing.procs import proc_env, start_proc
from pickbus.v1 import camera_pb2, common_pb2, robot_pb2
from pickbus.world.config import load_world
from tests.unit.test_realism import cell  # noqa: F401  (the fixture: one SimCell of seed 4)

WORLD = load_world()
ARM = "blue"


def _grey(m: camera_pb2.CameraImage) -> np.ndarray:
    if m.encoding == camera_pb2.CameraImage.JPEG:
        return np.asarray(cv2.imdecode(np.frombuffer(m.data, np.uint8), cv2.IMREAD_GRAYSCALE), float)
    rgb = np.frombuffer(m.data, np.uint8).reshape(m.height, m.width, 3)
    return np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), float)


@dataclasses.dataclass
class Received:
    frames: list[camera_pb2.CameraImage]
    latency_ms: list[float]
    q: np.ndarray


def _receive(router: str, level: str, n_frames: int = 24) -> Received:
    """Start a sim at ``level``, collect ``n_frames`` camera frames (with the sim time at which each
    arrived, from the clock) and the joint readings of the arm at rest, stop it. At half real time:
    the machine's own delivery delay (an image is bulk traffic; a loaded CI machine once added
    ~20 ms at p90) then counts half in sim time, against the simulated 30-80 ms."""
    bus = BusConfig(cell=f"realism{level}", connect=(router,))
    sim = start_proc(f"sim-{level}", [sys.executable, "-m", "pickbus.cli.main", "sim", "--teams", ARM, "--seed", "2",
                                      "--speed", "0.5", "--realism", level], env=proc_env(bus))
    try:
        with Node("probe", bus) as node:
            lock = threading.Lock()
            clock = [-1]
            frames: list[camera_pb2.CameraImage] = []
            lat: list[float] = []

            def on_clock(m: common_pb2.Clock) -> None:
                with lock:
                    clock[0] = max(clock[0], int(m.header.stamp_ns))

            def on_image(m: camera_pb2.CameraImage) -> None:
                with lock:
                    if clock[0] >= 0:
                        lat.append((clock[0] - m.header.stamp_ns) * 1e-6)
                    frames.append(m)

            node.subscribe(keys.CLOCK, common_pb2.Clock, on_clock)
            node.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage, on_image, arm=ARM)
            js = node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, queue_size=4096, arm=ARM)
            deadline = time.monotonic() + 180.0
            while time.monotonic() < deadline:
                with lock:
                    if len(frames) >= n_frames:
                        break
                time.sleep(0.05)
            q = np.array([m.position for m in js.drain()])
            with lock:
                assert len(frames) >= n_frames, "too few frames:\n" + sim.log()[-2000:]
                return Received(list(frames), list(lat), q)
    finally:
        assert sim.stop() == 0, sim.log()[-2000:]


@pytest.fixture(scope="module")
def typical(router: str) -> Received:
    return _receive(router, "typical")


@pytest.fixture(scope="module")
def off(router: str) -> Received:
    return _receive(router, "off")


def _temporal_noise_dn(frames: list[camera_pb2.CameraImage]) -> float:
    """Median absolute difference (DN) between consecutive frames of the static scene (the turntable's
    few moving pixels do not move the median)."""
    g = [_grey(f) for f in frames[-6:]]
    return float(np.median([np.median(np.abs(a - b)) for a, b in zip(g, g[1:])]))


def test_sensor_noise_in_a_static_scene(typical: Received, off: Received) -> None:
    assert _temporal_noise_dn(typical.frames) >= 0.9
    assert _temporal_noise_dn(off.frames) == 0.0
    g = _grey(typical.frames[-1])
    assert 20 < g.mean() < 235  # exposed, not black or white


def test_jpeg_and_the_published_distortion(typical: Received, off: Received) -> None:
    t, o = typical.frames[-1], off.frames[-1]
    assert t.encoding == camera_pb2.CameraImage.JPEG and o.encoding == camera_pb2.CameraImage.RGB8
    assert len(t.data) < 0.25 * 800 * 448 * 3  # compressed
    assert list(t.intrinsics.distortion) == pytest.approx(list(WORLD.realism.camera.distortion))
    assert list(o.intrinsics.distortion) == []


@pytest.mark.realtime   # arrival read on the sim's clock as it reaches this process: wall-clock delivery
def test_latency_between_exposure_and_arrival(typical: Received, off: Received) -> None:
    """Image stamps are the exposure time; the sim time when a frame arrives is later by 30-80 ms
    (clock published every 4 ms: measured to within one clock period)."""
    lat_t, lat_o = np.array(typical.latency_ms[3:]), np.array(off.latency_ms[3:])
    assert 30.0 <= float(np.median(lat_t)) <= 80.0, lat_t
    assert float(np.percentile(lat_t, 10)) >= 25.0 and float(np.percentile(lat_t, 90)) <= 90.0, lat_t
    assert float(np.std(lat_t)) > 5.0, "the latency has jitter"
    assert float(np.median(lat_o)) <= 8.0, lat_o
    stamps = [f.header.stamp_ns for f in typical.frames]
    assert stamps == sorted(stamps), "frames arrive in exposure order"


def test_joint_readings_are_noisy_only_with_realism(typical: Received, off: Received) -> None:
    dt, do = np.diff(typical.q[-300:], axis=0), np.diff(off.q[-300:], axis=0)
    sigma = WORLD.realism.robot.q_noise_rad
    assert float(np.std(dt[:, 0])) == pytest.approx(np.sqrt(2) * sigma, rel=0.3)
    assert float(np.max(np.abs(do))) < 1e-6




def test_world_varies_block_friction_mass_and_the_turntable_speed(cell: SimCell) -> None:
    fric0 = np.array(cell.model.geom_friction[cell.index.block_geom, 0])
    mass0 = np.array(cell.model.body_mass[cell.index.block_body])
    r = SimRealism(cell, WORLD, 4, "typical", (ARM,))
    kf = cell.model.geom_friction[cell.index.block_geom, 0] / fric0
    km = cell.model.body_mass[cell.index.block_body] / mass0
    for k in (kf, km):
        assert np.all(np.abs(k - 1) <= 0.2 + 1e-9) and np.std(k) > 0.03
    assert r.drift is not None
    k = np.array([r.drift.factor(t) for t in np.arange(0.0, 240.0, 0.5)])
    assert np.all(np.abs(k - 1) <= WORLD.realism.world.turntable_drift_frac + 1e-9)
    assert k.max() - k.min() > 0.02, "the speed drifts over a match"
    for _ in range(10):  # 5 s of physics: the disk turns at the drifting speed
        r.step()
        cell.step(250)
    want = cell.layout.turntable_speed * r.drift.factor(cell.time)
    assert cell.turntable_speed() == pytest.approx(want, rel=0.005)
