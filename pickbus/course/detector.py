"""``core.interfaces.ObjectDetector`` on the bus: the blocks perception sees from the arm's camera.

Detections come from the perception service (AprilTags in the camera's pixels, as in the real
lab; never ``sim/truth``): the newest processed image's blocks, so only blocks in the camera's
view. Each is given in the camera's optical frame, as the course gives it:
``H_camera_block = inv(FK(q) @ H_ee_camera) @ T_base_block`` with ``q`` the joint state at the
image's stamp (the same ``q`` perception used to put the block in the base frame), names through
:mod:`pickbus.course.names`.
"""

from __future__ import annotations

import numpy as np

from pickbus.course.names import course_name
from pickbus.course.session import CourseSession, session
from pickbus.geometry import FloatArray
from pickbus.kin.fk import fk_tcp

__all__ = ["ObjectDetector", "MAX_AGE_S"]

#: detections of an image older than this (bus s) are not returned
MAX_AGE_S = 1.0


class ObjectDetector:
    """The course's ``ObjectDetector`` for the session's team."""

    def __init__(self) -> None:
        self._s: CourseSession = session()
        self.team = self._s.team
        self.block_size = 0.05   # the course's value (the blocks are 0.0508 m)
        self.H_ee_camera = self._s.world.T_ee_camera

    def get_detections(self) -> list[tuple[str, FloatArray]]:
        """A fresh list of ``(name, H_camera_block)`` (4x4 arrays the caller may change) of the
        blocks in the newest processed image (none if it is older than :data:`MAX_AGE_S`)."""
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

    def get_mid_rgb(self) -> None:
        """The fixed middle camera's colour image: None (the sim has no middle camera yet)."""
        return None

    def get_mid_depth(self) -> None:
        """The fixed middle camera's depth image: None (the sim has no middle camera yet)."""
        return None
