"""Bus camera frames as the course layer reads them: the one check that a raw frame's data fits its
size (the middle camera's arrays in :mod:`pickbus.course.detector`, the ROS ``sensor_msgs/Image`` of
:mod:`pickbus.course.topics`)."""

from __future__ import annotations

from pickbus.v1 import camera_pb2

__all__ = ["raw_frame_size"]


def raw_frame_size(msg: camera_pb2.CameraImage, encoding: int, px_bytes: int) -> tuple[int, int, int] | None:
    """(width, height, step in bytes) of a raw ``encoding`` frame of ``px_bytes`` bytes a pixel
    whose data fits them (``step`` 0: packed rows), else None."""
    w, h = int(msg.width), int(msg.height)
    step = int(msg.step) or w * px_bytes
    if msg.encoding != encoding or w <= 0 or h <= 0 or step < w * px_bytes or len(msg.data) != step * h:
        return None
    return w, h, step
