"""The fixed middle camera (issue 25): the course's depth camera at world (0.8, 0, 0.5), RGB and depth.

The sim's frames are checked against its geometry through the world config's camera model alone
(``world.T_world_mid_camera``, ``world.mid_camera_intrinsics``): a pixel's ray must meet the
turntable top and a block (its pose from ``sim/truth`` at the frame's stamp) at the depth the frame
says, and the colours there must be theirs. The sim renders the camera only while someone
subscribes (its counters say so). The course's ``ObjectDetector.get_mid_rgb`` / ``get_mid_depth``
give the frames on the bus as the course did (BGR uint8, float32 metres). The camera model alone and
malformed frames, no sim: tests/unit/test_mid_camera.py (its ray and projection helpers are used here).
"""

from __future__ import annotations

import sys
import threading
import time
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.course.detector import MAX_AGE_S, ObjectDetector
from pickbus.course.session import CourseSession, install
from pickbus.geometry import FloatArray
from pickbus.testing.procs import Proc, proc_env, start_proc
from pickbus.v1 import camera_pb2, common_pb2, sim_pb2
from pickbus.world.config import load_world
from tests.unit.test_mid_camera import _project, _rays

WORLD = load_world()
MID = WORLD.mid_camera
E = camera_pb2.CameraImage


def _counters(node: Node, timeout_s: float = 10.0) -> dict[str, int]:
    st = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, queue_size=2, service="sim")
    try:
        return {c.name: c.value for c in st.recv(timeout_s=timeout_s).counters}
    finally:
        st.undeclare()


def _box_depth(T_world_block: FloatArray, half: float, us: FloatArray, vs: FloatArray) -> FloatArray:
    """Depth at which each pixel's ray enters the cube (NaN: it misses), by the slab method."""
    o, d = _rays(us, vs)
    R, c = T_world_block[:3, :3], T_world_block[:3, 3]
    o_b, d_b = (o - c) @ R, d @ R   # in the block frame
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (-half - o_b) / d_b, (half - o_b) / d_b
    t_near = np.nanmax(np.minimum(t1, t2), axis=-1)
    t_far = np.nanmin(np.maximum(t1, t2), axis=-1)
    return np.where(t_near <= t_far, t_near, np.nan)


@pytest.fixture(scope="module")
def sim(router: str) -> Iterator[tuple[BusConfig, Proc]]:
    bus = BusConfig(cell="midcam", connect=(router,))
    proc = start_proc("sim-mid", [sys.executable, "-m", "pickbus.cli.main", "sim", "--teams", "blue", "--seed", "3",
                                  "--speed", "1", "--no-camera", "--mid-camera"], env=proc_env(bus))
    with Node("probe", bus) as probe:
        clock = probe.subscribe(keys.CLOCK, common_pb2.Clock, queue_size=2)
        try:
            clock.recv(timeout_s=60.0)
        except Exception:
            proc.stop()
            raise AssertionError("sim did not start:\n" + proc.log()[-3000:])
    yield bus, proc
    assert proc.stop() == 0, "sim did not shut down cleanly:\n" + proc.log()[-3000:]


def test_mid_camera_matches_the_sims_geometry_and_renders_only_when_watched(sim: tuple[BusConfig, Proc]) -> None:
    bus, _ = sim
    with Node("mid-test", bus) as node:
        # nobody subscribes yet: every due frame is skipped and counted, none rendered
        c0 = _counters(node)
        assert c0.get("mid_camera_unwatched", 0) > 0, c0
        assert c0.get("mid_camera_rgb", 0) == 0 and c0.get("mid_camera_depth", 0) == 0, c0
        # depth alone: only depth is rendered
        depth_sub = node.subscribe(keys.MID_DEPTH, E, queue_size=8)
        depth_sub.recv(timeout_s=30.0)
        c1 = _counters(node)
        assert c1.get("mid_camera_depth", 0) > 0 and c1.get("mid_camera_rgb", 0) == 0, c1
        truth_sub = node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=64)
        rgb_sub = node.subscribe(keys.MID_IMAGE, E, queue_size=8)
        frames: dict[int, dict[str, object]] = {}
        deadline = time.monotonic() + 30.0
        pair: dict[str, object] | None = None
        while pair is None and time.monotonic() < deadline:
            for name, sub in (("rgb", rgb_sub), ("depth", depth_sub), ("truth", truth_sub)):
                for m in sub.drain():
                    frames.setdefault(int(m.header.stamp_ns), {})[name] = m
            pair = next((f for f in frames.values() if len(f) == 3), None)
            time.sleep(0.05)
        assert pair is not None, "no RGB, depth and truth at one stamp"
    rgb_msg, depth_msg, truth = pair["rgb"], pair["depth"], pair["truth"]
    assert isinstance(rgb_msg, E) and isinstance(depth_msg, E) and isinstance(truth, sim_pb2.SimTruth)

    # the frames carry the world config's camera model
    fx, fy, cx, cy, w, h = WORLD.mid_camera_intrinsics
    for m, enc in ((rgb_msg, E.RGB8), (depth_msg, E.DEPTH_32FC1)):
        assert (m.width, m.height, m.encoding, m.header.frame_id) == (w, h, enc, "mid_camera")
        k = m.intrinsics
        assert (k.width, k.height) == (w, h) and np.allclose((k.fx, k.fy, k.cx, k.cy), (fx, fy, cx, cy))
        assert m.extrinsics.parent_frame_id == "world"
        assert np.allclose(matrix_from_pose(m.extrinsics.pose), WORLD.T_world_mid_camera, atol=1e-9)
    assert (w, h, round(fx, 2)) == (640, 480, 554.26)
    rgb = np.frombuffer(rgb_msg.data, np.uint8).reshape(h, w, 3)
    depth = np.frombuffer(depth_msg.data, "<f4").reshape(h, w)
    finite = depth[np.isfinite(depth)]
    assert finite.size > 0.5 * depth.size
    assert finite.min() >= MID.depth_range[0] and finite.max() <= MID.depth_range[1]

    # the turntable's centre (no block can hide it from here): its top plane's depth, its light grey
    centre = (*WORLD.turntable.centre_xy, WORLD.turntable.top_z)
    u, v, _ = _project(centre)
    assert 0 <= u < w and 0 <= v < h
    ui, vi = int(round(u)), int(round(v))
    o, d = _rays([ui], [vi])
    expected = (WORLD.turntable.top_z - o[2]) / d[0, 2]
    assert depth[vi, ui] == pytest.approx(expected, abs=0.003), (depth[vi, ui], expected)
    grey = rgb[vi, ui].astype(int)
    assert grey.min() > 120 and grey.max() - grey.min() < 25, grey

    # the dynamic block nearest the camera: the depth over its silhouette is the ray-cube entry depth
    dyn = [b for b in truth.blocks if b.block_id.startswith("dynamic")]
    near = max(dyn, key=lambda b: b.pose.position.x)
    T_block = matrix_from_pose(near.pose)
    half = WORLD.blocks.edge / 2
    corners = np.array([T_block[:3, 3] + T_block[:3, :3] @ np.array([sx, sy, sz]) * half
                        for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
    uvz = np.array([_project(p) for p in corners])
    u0, v0 = np.floor(uvz[:, :2].min(axis=0)).astype(int) - 2
    u1, v1 = np.ceil(uvz[:, :2].max(axis=0)).astype(int) + 2
    assert 0 <= u0 and u1 < w and 0 <= v0 and v1 < h, "the nearest block is in view"
    vv, uu = np.mgrid[v0:v1 + 1, u0:u1 + 1]
    ideal = _box_depth(T_block, half, uu.astype(float), vv.astype(float))
    hit = np.isfinite(ideal)
    # inside the silhouette, away from its edge by a pixel (the rasteriser's edge may differ by one)
    inner = hit.copy()
    inner[1:-1, 1:-1] &= hit[:-2, 1:-1] & hit[2:, 1:-1] & hit[1:-1, :-2] & hit[1:-1, 2:]
    inner[[0, -1], :] = inner[:, [0, -1]] = False
    got = depth[v0:v1 + 1, u0:u1 + 1]
    err = np.abs(got[inner] - ideal[inner])
    assert inner.sum() > 200, inner.sum()
    assert np.median(err) < 0.001 and np.percentile(err, 99) < 0.003, (np.median(err), err.max())
    # just outside it the depth is farther (the turntable behind): the block is where the camera model says
    ring = ~hit
    ring[1:-1, 1:-1] &= hit[:-2, 1:-1] | hit[2:, 1:-1] | hit[1:-1, :-2] | hit[1:-1, 2:]
    ring[[0, -1], :] = ring[:, [0, -1]] = False
    behind = got[ring & np.isfinite(got)]
    assert behind.size > 20 and np.median(behind) > np.median(ideal[inner]) + 0.01
    # its faces: the tag's black and white cells, the block's yellow border, nothing of the turntable grey
    patch = rgb[v0:v1 + 1, u0:u1 + 1][inner].astype(int)
    assert (patch.max(axis=1) < 70).sum() > 100, "no black tag cells on the block"
    r_, g_, b_ = patch[:, 0], patch[:, 1], patch[:, 2]
    assert ((r_ > 100) & (g_ > 80) & (b_ < 0.6 * r_)).sum() > 50, "no yellow block border"


def test_course_detector_gives_the_mid_frames_as_the_course(router: str, cell: str) -> None:
    """get_mid_rgb / get_mid_depth: the newest frames on the bus as (H, W, 3) uint8 BGR and (H, W)
    float32 m; the first call waits for one; a stale frame gives None."""
    bus = BusConfig(cell=cell, connect=(router,))
    w, h = MID.width, MID.height
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 3.0, (h, w)).astype(np.float32)
    depth[:10] = np.nan
    stop = threading.Event()
    s = CourseSession("blue", bus, world=WORLD)
    install(s)
    try:
        with Node("fake-sim", bus) as fake:
            pubs = (fake.publisher(keys.MID_IMAGE, E), fake.publisher(keys.MID_DEPTH, E))
            frames = (E(width=w, height=h, step=w * 3, encoding=E.RGB8, data=rgb.tobytes()),
                      E(width=w, height=h, step=w * 4, encoding=E.DEPTH_32FC1, data=depth.astype("<f4").tobytes()))

            def stream() -> None:   # as the sim: frames while subscribed, stamped now (bus time)
                while not stop.is_set():
                    for p, f in zip(pubs, frames):
                        f.header.stamp_ns = 0
                        p.put(f)
                    stop.wait(0.05)

            th = threading.Thread(target=stream, daemon=True)
            th.start()
            det = ObjectDetector()
            got_rgb = det.get_mid_rgb()   # the first call waits for a frame
            got_depth = det.get_mid_depth()
            assert got_rgb is not None and got_depth is not None
            assert got_rgb.shape == (h, w, 3) and got_rgb.dtype == np.uint8
            assert np.array_equal(got_rgb, rgb[:, :, ::-1]), "BGR, as the course's cv_bridge bgr8"
            assert got_depth.shape == (h, w) and got_depth.dtype == np.float32
            assert np.array_equal(got_depth, depth, equal_nan=True)
            got_rgb[:] = 0   # the caller's own copy
            again = det.get_mid_rgb()
            assert again is not None and np.array_equal(again, rgb[:, :, ::-1])
            stop.set()
            th.join(timeout=5.0)
            t0 = time.monotonic()
            time.sleep(MAX_AGE_S + 0.3)
            assert det.get_mid_rgb() is None and det.get_mid_depth() is None, "a stale frame is not returned"
            assert time.monotonic() - t0 < MAX_AGE_S + 1.0, "later calls do not wait"
    finally:
        stop.set()
        install(None)
        s.close()
