"""The course layer's ROS messages (:mod:`pickbus.course.topics`) round-trip as JSON, as they cross
the bus. ``rospy.Publisher`` / ``rospy.Subscriber`` on a real router and under ``pickbus course
run``: tests/system/test_course_rospy.py."""

from __future__ import annotations

import numpy as np
import pytest

from pickbus.course import ros_msgs as M
from pickbus.course import topics
from pickbus.course.rospy_api import Duration, Time


def test_messages_round_trip_as_json() -> None:
    pa = M.PoseArray(M.Header(7, Time(3, 5), "world"), [M.Pose(M.Point(1, 2, 3), M.Quaternion(0, 0, 0, 1))] * 2)
    img = M.Image(M.Header(), 2, 2, "mono8", 0, 2, bytes([0, 255, 7, 9]))
    ma = M.Float64MultiArray(M.MultiArrayLayout([M.MultiArrayDimension("q", 7, 7)]), list(np.arange(3.0)))
    for msg in (pa, img, ma, M.Duration(Duration(-1.5)), M.Empty()):
        assert topics.from_json(type(msg), topics.to_json(msg)) == msg
    assert topics.from_json(M.Point, '{"x": 1}') == M.Point(1.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        topics.from_json(M.PoseArray, '{"poses": 3}')
