"""``geometry_msgs``: its message classes in ``geometry_msgs.msg`` (:mod:`pickbus.course.ros_msgs`)."""

from . import msg

__all__ = ["msg"]
