"""``std_msgs.msg``: the message classes of :mod:`pickbus.course.ros_msgs` (ROS field names,
order and defaults); any other name raises ``NotImplementedError`` naming it."""

from typing import Any

from pickbus.course.ros_msgs import (
    Header, Bool, String, Float32, Float64, Int8, Int16, Int32, Int64, UInt8, UInt16, UInt32, UInt64,
    Empty, Time, Duration, ColorRGBA, MultiArrayDimension, MultiArrayLayout, Float32MultiArray,
    Float64MultiArray, Int32MultiArray,
    unsupported_message)

__all__ = ["Header", "Bool", "String", "Float32", "Float64", "Int8", "Int16", "Int32", "Int64", "UInt8",
           "UInt16", "UInt32", "UInt64", "Empty", "Time", "Duration", "ColorRGBA",
           "MultiArrayDimension", "MultiArrayLayout", "Float32MultiArray", "Float64MultiArray",
           "Int32MultiArray"]


def __getattr__(name: str) -> Any:
    return unsupported_message("std_msgs", name)
