"""``std_msgs``: its message classes in ``std_msgs.msg`` (:mod:`pickbus.course.ros_msgs`)."""

from . import msg

__all__ = ["msg"]
