"""``rospy``: the minimal stand-in of :mod:`pickbus.course.rospy_api`, with ``Publisher`` and
``Subscriber`` of :mod:`pickbus.course.topics` (imported on first use); any other name raises
``NotImplementedError`` naming the call."""

from typing import Any

from pickbus.course.rospy_api import (Duration, Rate, ROSException, ROSInterruptException, Time, get_param,
                                      get_rostime, get_time, has_param, init_node, is_shutdown, logdebug, logerr,
                                      logfatal, loginfo, logwarn, on_shutdown, signal_shutdown, sleep, spin,
                                      unsupported)

__all__ = ["Duration", "Rate", "ROSException", "ROSInterruptException", "Time", "get_param", "get_rostime",
           "get_time", "has_param", "init_node", "is_shutdown", "logdebug", "logerr", "logfatal", "loginfo",
           "logwarn", "on_shutdown", "signal_shutdown", "sleep", "spin", "Publisher", "Subscriber"]

_TOPICS = ("Publisher", "Subscriber")


def __getattr__(name: str) -> Any:
    if name in _TOPICS:   # the bus session's module: not loaded by a script that only uses rospy's time
        from pickbus.course import topics

        return getattr(topics, name)
    return unsupported(name)
