"""The course framework's pure parts (:mod:`pickbus.course`): the name table, the course's
transform conventions, the move timing, the camera-frame conversion, rospy parameters and time.
The course on the bus (``pickbus course run``, the course classes against a real sim):
tests/system/test_course.py."""

from __future__ import annotations

import numpy as np
import pytest

from pickbus.course import UnsupportedCall, names, rospy_api
from pickbus.course.moves import course_duration, quintic_trajectory
from pickbus.course.params import set_params
from pickbus.course.safety import Safety
from pickbus.course.utils import pitch, roll, transform, trans, yaw
from pickbus.kin.fk import fk_tcp
from pickbus.kin.panda import PandaModel
from pickbus.world.config import load_world

WORLD = load_world()


def test_name_table_maps_world_and_course_names() -> None:
    t = names.table("blue")
    assert t["static_blue_0"] == "cube1_static" and t["static_blue_3"] == "cube4_static"
    assert t["dynamic_0"] == "cube5_dynamic" and t["dynamic_7"] == "cube12_dynamic"
    assert names.course_name("static_red_1", "blue") is None          # not ours: no course name
    assert names.course_name("static_red_1", "red") == "cube2_static"
    assert all(names.world_name(c, "blue") == w for w, c in t.items())
    assert {s.name for s in WORLD.block_specs} >= set(t)


def test_course_transform_conventions() -> None:
    a = 0.3
    c, s = np.cos(a), np.sin(a)
    assert np.allclose(pitch(a)[:3, :3], [[c, 0, -s], [0, 1, 0], [s, 0, c]])   # the course's own pitch
    assert np.allclose(roll(a)[:3, :3], [[1, 0, 0], [0, c, -s], [0, s, c]])
    assert np.allclose(yaw(a)[:3, :3], [[c, -s, 0], [s, c, 0], [0, 0, 1]])
    T = transform([0.1, 0.2, 0.3], [0.1, 0.2, 0.3])
    assert np.allclose(T, trans([0.1, 0.2, 0.3]) @ roll(0.1) @ pitch(0.2) @ yaw(0.3))


def test_move_duration_follows_the_course_formula_within_the_limits() -> None:
    m = PandaModel.from_world(WORLD)
    q0 = np.array(WORLD.panda.neutral, float)
    q1 = q0 + np.array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0, 0.0])
    assert course_duration(q0, q1, 0.15, m.vmax) == pytest.approx(2.0 / 2.61 / 0.15)
    assert course_duration(q0, q0 + 0.01, 0.5, m.vmax) == pytest.approx(0.5 / 0.5)   # 0.5 s a joint at least
    traj, T = quintic_trajectory(q0, q1, course_duration(q0, q1, 0.15, m.vmax), m)
    assert T == pytest.approx(2.0 / 2.61 / 0.15)
    pts = np.array([p.position for p in traj.points])
    vel = np.array([p.velocity for p in traj.points])
    assert np.allclose(pts[-1], q1) and np.all(np.abs(vel) <= m.vmax)
    _, T_fast = quintic_trajectory(q0, q1, course_duration(q0, q1, 1.0, m.vmax), m)   # ratio 1: stretched
    assert T_fast > 2.0 / 2.61


def test_camera_frame_detection_matches_the_course_formula() -> None:
    """H_camera_block = inv(FK(q) @ H_ee_camera) @ T_base_block, so a script's
    FK(q) @ H_ee_camera @ H_camera_block gives the block back in the base frame."""
    q = np.array([0.1, -0.4, 0.0, -2.2, 0.0, 1.9, 0.7])
    T_base_block = transform([0.55, 0.17, 0.2254], [0.0, 0.0, 0.4])
    T_base_camera = fk_tcp(q) @ WORLD.T_ee_camera
    H = np.linalg.inv(T_base_camera) @ T_base_block
    assert H[2, 3] > 0  # in front of the camera
    assert np.allclose(fk_tcp(q) @ WORLD.T_ee_camera @ H, T_base_block)


def test_safety_and_rospy_parameters() -> None:
    assert Safety().test_new_configuration(WORLD.panda.neutral)
    assert not Safety().test_new_configuration([0.0, 1.5, 0.0, -0.9, 0.0, 2.6, 0.785])
    set_params({"team": "red", "/speed": 0.5})
    try:
        assert rospy_api.get_param("team") == "red" and rospy_api.get_param("~speed") == 0.5
        assert rospy_api.get_param("missing", 3) == 3
        with pytest.raises(KeyError):
            rospy_api.get_param("missing")
    finally:
        set_params({})
    d = rospy_api.Duration(1.5)
    assert d.secs == 1 and d.nsecs == 500_000_000 and d.to_sec() == 1.5
    assert (rospy_api.Time(3.0) - rospy_api.Time(1.0)).to_sec() == 2.0
    assert isinstance(UnsupportedCall("x"), NotImplementedError)
