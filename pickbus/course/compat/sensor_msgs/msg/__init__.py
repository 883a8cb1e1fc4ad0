"""``sensor_msgs.msg``: the message classes of :mod:`pickbus.course.ros_msgs` (ROS field names,
order and defaults); any other name raises ``NotImplementedError`` naming it."""

from typing import Any

from pickbus.course.ros_msgs import (
    JointState, Image, CompressedImage, RegionOfInterest, CameraInfo,
    unsupported_message)

__all__ = ["JointState", "Image", "CompressedImage", "RegionOfInterest", "CameraInfo"]


def __getattr__(name: str) -> Any:
    return unsupported_message("sensor_msgs", name)
