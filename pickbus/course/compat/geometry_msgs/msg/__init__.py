"""``geometry_msgs.msg``: the message classes of :mod:`pickbus.course.ros_msgs` (ROS field names,
order and defaults); any other name raises ``NotImplementedError`` naming it."""

from typing import Any

from pickbus.course.ros_msgs import (
    Point, Point32, Vector3, Quaternion, Pose, Pose2D, PoseStamped, PoseArray, PoseWithCovariance,
    PointStamped, Vector3Stamped, QuaternionStamped, Transform, TransformStamped, Twist,
    TwistStamped, Accel, Wrench, WrenchStamped,
    unsupported_message)

__all__ = ["Point", "Point32", "Vector3", "Quaternion", "Pose", "Pose2D", "PoseStamped", "PoseArray",
           "PoseWithCovariance", "PointStamped", "Vector3Stamped", "QuaternionStamped", "Transform",
           "TransformStamped", "Twist", "TwistStamped", "Accel", "Wrench", "WrenchStamped"]


def __getattr__(name: str) -> Any:
    return unsupported_message("geometry_msgs", name)
