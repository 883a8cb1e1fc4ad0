"""``core.interfaces.ObjectDetector`` on the bus: the blocks perception sees from the arm's camera.

Detections come from the perception service (AprilTags in the camera's pixels, as in the real
lab; never ``sim/truth``): the newest processed image's blocks, so only blocks in the camera's
view. Each is given in the camera's optical frame, as the course gives it:
``H_camera_block = inv(FK(q) @ H_ee_camera) @ T_base_block`` with ``q`` the joint state at the
image's stamp (the same ``q`` perception used to put the block in the base frame), names through
:mod:`pickbus.course.names`.

The fixed middle camera (``get_mid_rgb`` / ``get_mid_depth``) is the sim's ``sim/mid/image`` and
``sim/mid/depth`` (``world.mid_camera``: the course's depth camera at world (0.8, 0, 0.5) looking
back at the turntable). Each is subscribed on its first call, which waits up to
:data:`MID_FIRST_WAIT_S` for a frame (the sim renders it only while someone subscribes); later
calls return at once. As the course converts them: colour in BGR order (cv_bridge ``bgr8``), depth
as float32 metres along the optical axis (``32FC1`` passed through; NaN where there is no reading).
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from pickbus.bus import keys
from pickbus.bus.keys import KeySpec
from pickbus.course.camera_demand import fresh_detections
from pickbus.course.frames import raw_frame_size
from pickbus.course.names import course_name
from pickbus.course.session import CourseSession, note, session
from pickbus.geometry import FloatArray
from pickbus.kin.fk import fk_tcp
from pickbus.v1 import camera_pb2

__all__ = ["ObjectDetector", "MAX_AGE_S", "MID_FIRST_WAIT_S", "mid_bgr", "mid_depth"]

#: detections of an image older than this (bus s) are not returned; nor a middle-camera frame
MAX_AGE_S = 1.0
#: how long the first ``get_mid_rgb`` / ``get_mid_depth`` waits for a frame: bus s under lockstep,
#: wall s otherwise (the sim starts rendering once it sees the subscriber: 10 frames a sim second)
MID_FIRST_WAIT_S = 2.0

U8Image = npt.NDArray[np.uint8]
F32Image = npt.NDArray[np.float32]
_E = camera_pb2.CameraImage


def mid_bgr(msg: camera_pb2.CameraImage) -> U8Image | None:
    """A middle-camera colour frame as the course gives it: a fresh (H, W, 3) uint8 BGR array (RGB8,
    JPEG or PNG on the bus); None for a frame that does not decode."""
    if msg.encoding in (_E.JPEG, _E.PNG):
        img = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        return None if img is None else np.ascontiguousarray(img, dtype=np.uint8)
    size = raw_frame_size(msg, _E.RGB8, 3)
    if size is None:
        return None
    w, h, step = size
    rgb = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, step)[:, : w * 3].reshape(h, w, 3)
    return np.ascontiguousarray(rgb[:, :, ::-1])


def mid_depth(msg: camera_pb2.CameraImage) -> F32Image | None:
    """A middle-camera depth frame as the course gives it: a fresh (H, W) float32 array, m along the
    optical axis, NaN where there is no reading; None for a frame that is not DEPTH_32FC1 of its size."""
    size = raw_frame_size(msg, _E.DEPTH_32FC1, 4)
    if size is None or size[2] % 4:
        return None
    w, h, step = size
    return np.array(np.frombuffer(msg.data, dtype="<f4").reshape(h, step // 4)[:, :w], dtype=np.float32)


class ObjectDetector:
    """The course's ``ObjectDetector`` for the session's team."""

    def __init__(self) -> None:
        self._s: CourseSession = session()
        self.team = self._s.team
        self.block_size = 0.05   # the course's value (the blocks are 0.0508 m)
        self.H_ee_camera = self._s.world.T_ee_camera
        self._mid_asked: set[str] = set()   # the middle-camera keys this detector has read

    def get_detections(self) -> list[tuple[str, FloatArray]]:
        """A fresh list of ``(name, H_camera_block)`` (4x4 arrays the caller may change) of the
        blocks in the newest processed image (none if it is older than :data:`MAX_AGE_S`). Under
        lockstep the image is one taken at the call (the camera renders on demand:
        :mod:`pickbus.course.camera_demand`)."""
        fresh_detections(self._s)
        frames = self._s.detections.frames_since(self._s.node.clock.now() - MAX_AGE_S)
        if not frames:
            return []
        out: list[tuple[str, FloatArray]] = []
        for b in frames[-1].blocks:
            name = course_name(b.name, self.team)
            q = self._s.history.q_at(b.stamp_s)
            if name is None or q is None:
                continue
            T_base_camera = fk_tcp(q, self._s.model) @ self.H_ee_camera
            out.append((name, np.array(np.linalg.inv(T_base_camera) @ b.T_base_block)))
        return out

    def get_H_ee_camera(self) -> FloatArray:
        """The configured camera extrinsics: the optical frame in the end-effector (TCP) frame."""
        return np.array(self.H_ee_camera)

    def get_mid_rgb(self) -> U8Image | None:
        """The fixed middle camera's newest colour image: a fresh (H, W, 3) uint8 array in BGR order
        (the course's cv_bridge ``bgr8``; 480 x 640 in the packaged world), or None if no frame has
        come or the newest is older than :data:`MAX_AGE_S` bus s. The camera is ``world.mid_camera``
        (its T_world_camera and intrinsics are in each frame on the bus, and in the world config)."""
        msg = self._mid_frame(keys.MID_IMAGE)
        return None if msg is None else mid_bgr(msg)

    def get_mid_depth(self) -> F32Image | None:
        """The fixed middle camera's newest depth image: a fresh (H, W) float32 array, m along the
        optical axis (z in the camera's optical frame; NaN outside ``world.mid_camera.depth_range``,
        0.5-3 m), or None as :meth:`get_mid_rgb`. Pixel (u, v) at depth z is the point
        ``z * inv(K) @ (u, v, 1)`` of the camera frame; the pixel grid is the colour image's."""
        msg = self._mid_frame(keys.MID_DEPTH)
        return None if msg is None else mid_depth(msg)

    def _mid_frame(self, row: KeySpec) -> camera_pb2.CameraImage | None:
        """The newest frame on ``row`` no older than :data:`MAX_AGE_S` (by its stamp); the first call
        subscribes and waits up to :data:`MID_FIRST_WAIT_S` for one (on the bus clock, so under
        lockstep the barrier sees the script waiting; not before the match starts there: no time
        passes then)."""
        s = self._s
        first = row.name not in self._mid_asked
        self._mid_asked.add(row.name)
        sub = s.lazy_subscriber(row, camera_pb2.CameraImage)
        clock = s.node.clock
        if first and sub.latest() is None and (s.started or not clock.lockstep):
            bus, wall = (MID_FIRST_WAIT_S, None) if clock.lockstep else (None, MID_FIRST_WAIT_S)
            with clock.cond:
                clock.wait(lambda: sub.latest() is not None, timeout_s=bus, wall_timeout_s=wall, on=(sub.key,))
            if sub.latest() is None:
                note(f"no middle camera frame on {sub.key} within {MID_FIRST_WAIT_S:g} s (is the sim running "
                     "with --mid-camera? `pickbus course run` starts it so)")
        msg = sub.latest()
        if msg is None or clock.now() - msg.header.stamp_ns * 1e-9 > MAX_AGE_S:
            return None
        return msg
