"""The fixed middle camera (issue 25) without a sim: its model comes from the world config alone
(the key table's rate, the pose looking back at the turntable, the whole disk in the image), and
malformed frames give None in the course's ``mid_bgr`` / ``mid_depth``. The sim's frames against
its geometry and the course's detector on the bus: tests/bus/test_mid_camera.py, which uses the
ray and projection helpers here."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pickbus.bus import keys
from pickbus.course.detector import mid_bgr, mid_depth
from pickbus.geometry import FloatArray
from pickbus.v1 import camera_pb2
from pickbus.world.config import load_world

WORLD = load_world()
MID = WORLD.mid_camera
E = camera_pb2.CameraImage


def _rays(us: npt.ArrayLike, vs: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """World origin and directions of the rays through pixels (us, vs), scaled so that the ray
    parameter is the depth along the optical axis (the direction's camera-frame z is 1)."""
    fx, fy, cx, cy, _, _ = WORLD.mid_camera_intrinsics
    u, v = np.asarray(us, float), np.asarray(vs, float)
    d_cam = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)
    T = WORLD.T_world_mid_camera
    return T[:3, 3], d_cam @ T[:3, :3].T


def _project(p_world: npt.ArrayLike) -> tuple[float, float, float]:
    """(u, v, depth) of a world point in the middle camera."""
    fx, fy, cx, cy, _, _ = WORLD.mid_camera_intrinsics
    p = np.linalg.inv(WORLD.T_world_mid_camera) @ np.r_[np.asarray(p_world, float), 1.0]
    return fx * p[0] / p[2] + cx, fy * p[1] / p[2] + cy, float(p[2])


def test_malformed_mid_frames_give_none() -> None:
    w, h = 8, 6
    ok_depth = E(width=w, height=h, step=w * 4, encoding=E.DEPTH_32FC1, data=np.ones((h, w), "<f4").tobytes())
    out = mid_depth(ok_depth)
    assert out is not None and out.shape == (h, w) and out.dtype == np.float32
    assert mid_depth(E(width=w, height=h, encoding=E.DEPTH_32FC1, data=b"\0" * 7)) is None
    assert mid_depth(E(width=w, height=h, step=w * 3, encoding=E.RGB8, data=b"\0" * (w * h * 3))) is None
    assert mid_bgr(E(width=w, height=h, encoding=E.RGB8, data=b"\0" * 5)) is None
    assert mid_bgr(E(width=w, height=h, encoding=E.JPEG, data=b"not a jpeg")) is None
    assert mid_bgr(E(width=0, height=h, encoding=E.RGB8)) is None
    padded = E(width=w, height=h, step=w * 3 + 2, encoding=E.RGB8, data=bytes(range(256))[: (w * 3 + 2)] * h)
    bgr = mid_bgr(padded)
    assert bgr is not None and bgr.shape == (h, w, 3)


def test_mid_camera_config_is_the_one_source() -> None:
    """The key table's rate and the camera model come from the world config."""
    assert keys.MID_IMAGE.rate_hz == keys.MID_DEPTH.rate_hz == MID.rate_hz
    T = WORLD.T_world_mid_camera
    assert np.allclose(T[:3, 3], MID.pos) and np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3))
    # the optical axis looks back at the turntable, 0.5 rad down: the image centre is its top at x = 0.25
    o, d = _rays([(MID.width - 1) / 2], [(MID.height - 1) / 2])
    t = (WORLD.turntable.top_z - o[2]) / d[0, 2]
    assert np.allclose(o + t * d[0], (0.2509, 0.0, 0.2), atol=1e-3)
    # the whole turntable disk is in the image
    for a in np.linspace(0, 2 * np.pi, 16, endpoint=False):
        u, v, z = _project((WORLD.turntable.radius * np.cos(a), WORLD.turntable.radius * np.sin(a),
                            WORLD.turntable.top_z))
        assert 0 <= u < MID.width and 0 <= v < MID.height and MID.depth_range[0] < z < MID.depth_range[1]
