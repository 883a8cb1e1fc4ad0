"""``rospy``: the minimal stand-in of :mod:`pickbus.course.rospy_api`; any other name raises
``NotImplementedError`` naming the call."""

from typing import Any

from pickbus.course.rospy_api import (Duration, Rate, ROSException, ROSInterruptException, Time, get_param,
                                      get_rostime, get_time, has_param, init_node, is_shutdown, logdebug, logerr,
                                      logfatal, loginfo, logwarn, on_shutdown, signal_shutdown, sleep, spin,
                                      unsupported)

__all__ = ["Duration", "Rate", "ROSException", "ROSInterruptException", "Time", "get_param", "get_rostime",
           "get_time", "has_param", "init_node", "is_shutdown", "logdebug", "logerr", "logfatal", "loginfo",
           "logwarn", "on_shutdown", "signal_shutdown", "sleep", "spin"]


def __getattr__(name: str) -> Any:
    return unsupported(name)
