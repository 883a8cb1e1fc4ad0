"""The course's environment in process (no bus): the ROS 1 modules and the clamp the robot accepts.

- ``tf.transformations`` keeps ROS's conventions (quaternions ``[x, y, z, w]``) on the
  ``transformations`` package; ROS messages have ROS's fields and defaults; the listener's frames
  are the cell's (FK of the joint state, the world config) and the script's own.
- The course clamp: a configuration beyond each joint's limit, on either side, clamped by the
  course layer, passes the bridge's own limit check, and so does the next move from a reading
  just beyond the limit.

A course script under ``pickbus course run`` (its modules, a missing one) and the tf broadcaster on
the bus: tests/bus/test_course_compat.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from bridge.limits import check_positions, check_trajectory
from pickbus.kin.joint_limits import CLAMP_MARGIN_RAD
from bridge.sim.robot import spec_from_world
from pickbus.course import UnsupportedCall, ros_msgs, tf_api
from pickbus.course import tf_transformations as tft
from pickbus.course.arm import COURSE_NEUTRAL, clamp_to_limits, move_trajectory
from pickbus.errors import PickbusError
from pickbus.kin.fk import fk_frames, fk_tcp
from pickbus.kin.panda import PandaModel
from pickbus.world.config import load_world

TEAM = "blue"
WORLD = load_world()
MODEL = PandaModel.from_world(WORLD)


# -- tf.transformations: ROS's API and conventions ------------------------------------------------
ROS_TRANSFORMATIONS = (
    "identity_matrix translation_matrix translation_from_matrix reflection_matrix reflection_from_matrix "
    "rotation_matrix rotation_from_matrix scale_matrix scale_from_matrix projection_matrix projection_from_matrix "
    "clip_matrix shear_matrix shear_from_matrix decompose_matrix compose_matrix orthogonalization_matrix "
    "superimposition_matrix euler_matrix euler_from_matrix euler_from_quaternion quaternion_from_euler "
    "quaternion_about_axis quaternion_matrix quaternion_from_matrix quaternion_multiply quaternion_conjugate "
    "quaternion_inverse quaternion_slerp random_quaternion random_rotation_matrix Arcball arcball_map_to_sphere "
    "arcball_constrain_to_axis arcball_nearest_axis vector_norm unit_vector random_vector inverse_matrix "
    "concatenate_matrices is_same_transform _EPS _NEXT_AXIS _AXES2TUPLE _TUPLE2AXES").split()


def test_tf_transformations_has_ros_api_with_xyzw_quaternions() -> None:
    assert [n for n in ROS_TRANSFORMATIONS if not hasattr(tft, n)] == []
    h = math.sqrt(0.5)
    assert np.allclose(tft.quaternion_from_euler(0, 0, math.pi / 2), (0, 0, h, h))
    assert np.allclose(tft.quaternion_about_axis(math.pi / 2, (1, 0, 0)), (h, 0, 0, h))
    rng = np.random.default_rng(1)
    for axes in ("sxyz", "rzyx", "szxz", "ryxy"):
        a = rng.uniform(-1.4, 1.4, 3)
        q = tft.quaternion_from_euler(a[0], a[1], a[2], axes)
        back = tft.euler_from_quaternion(q, axes)
        if axes in ("sxyz", "rzyx"):     # no repeated axis, |middle angle| < pi/2: the same angles
            assert np.allclose(back, a)
        assert np.allclose(tft.euler_matrix(*back, axes=axes), tft.euler_matrix(*a, axes=axes))
        assert np.allclose(tft.quaternion_matrix(q), tft.euler_matrix(*a, axes=axes))
        qm = tft.quaternion_from_matrix(tft.euler_matrix(*a, axes=axes))
        assert np.allclose(qm, q) or np.allclose(qm, -q)
    q0, q1 = tft.random_quaternion(rng.random(3)), tft.random_quaternion(rng.random(3))
    assert np.allclose(tft.quaternion_matrix(tft.quaternion_multiply(q1, q0)),
                       tft.quaternion_matrix(q1) @ tft.quaternion_matrix(q0))
    assert np.allclose(tft.quaternion_multiply(q0, tft.quaternion_inverse(q0)), (0, 0, 0, 1))
    assert np.allclose(tft.quaternion_slerp(q0, q1, 0.0), q0) and np.allclose(tft.quaternion_slerp(q0, q1, 1.0), q1)
    assert np.allclose(tft.Arcball(q0).matrix(), tft.quaternion_matrix(q0))
    # ROS's positional arguments the package made keyword-only
    assert tft.clip_matrix(-1, 1, -1, 1, 1, 10, True).shape == (4, 4)
    assert np.allclose(tft.unit_vector([3.0, 4.0, 0.0], None), (0.6, 0.8, 0.0))
    assert np.allclose(tft.vector_norm([[3.0, 4.0], [0.0, 0.0]], 0), (3.0, 4.0))
    out = np.empty(2)
    tft.vector_norm([[3.0, 0.0], [4.0, 0.0]], 0, out)
    assert np.allclose(out, (5.0, 0.0))


def test_ros_messages_have_ros_fields_and_defaults() -> None:
    p = ros_msgs.PoseStamped()
    assert (p.header.seq, p.header.frame_id, p.header.stamp.to_sec()) == (0, "", 0.0)
    assert (p.pose.position.x, p.pose.orientation.w) == (0.0, 0.0)
    a, b = ros_msgs.JointState(), ros_msgs.JointState()
    a.position.append(1.0)
    assert b.position == []                       # no shared default lists
    assert ros_msgs.Point(1, 2, 3).z == 3 and ros_msgs.Quaternion(w=1.0).w == 1.0
    assert ros_msgs.GEOMETRY_MSGS["TransformStamped"]._type == "geometry_msgs/TransformStamped"  # type: ignore[attr-defined]
    with pytest.raises(NotImplementedError, match="sensor_msgs.msg.PointCloud2"):
        ros_msgs.unsupported_message("sensor_msgs", "PointCloud2")


# -- tf: the listener's frames -------------------------------------------------------------------
def _cell(q: np.ndarray | None) -> tf_api.CellFrames:
    return tf_api.CellFrames(TEAM, MODEL, WORLD.T_world_base(TEAM), WORLD.T_ee_camera, lambda t_s: q)


def test_listener_gives_the_cells_frames_and_the_scripts_own() -> None:
    tf_api.reset()
    q = np.array(COURSE_NEUTRAL)
    tr = tf_api.Transformer(cell=_cell(q))
    B = WORLD.T_world_base(TEAM)
    T_base_tcp = fk_tcp(q, MODEL)

    def matrix(target: str, source: str) -> np.ndarray:
        t, r = tr.lookupTransform(target, source, None)
        return tf_api.matrix_from(t, r)

    assert np.allclose(matrix("world", "base"), B)
    assert np.allclose(matrix("/world", "endeffector"), B @ T_base_tcp)
    assert np.allclose(matrix("panda_link0", "panda_link4"), fk_frames(q, MODEL)[3])
    assert np.allclose(matrix("base", "camera"), T_base_tcp @ WORLD.T_ee_camera)
    assert np.allclose(matrix("endeffector", "world"), np.linalg.inv(B @ T_base_tcp))
    # the script's own frame, hung on the end effector
    ts = ros_msgs.TransformStamped(ros_msgs.Header(frame_id="endeffector"), "grasp",
                                   ros_msgs.Transform(ros_msgs.Vector3(0, 0, 0.1), ros_msgs.Quaternion(0, 0, 0, 1)))
    tr.setTransform(ts)
    assert np.allclose(matrix("base", "grasp")[:3, 3], (T_base_tcp @ np.array([0, 0, 0.1, 1.0]))[:3])
    assert tr.frameExists("grasp") and f"{TEAM}/grasp" in tr.getFrameStrings()
    ps = tr.transformPose("base", ros_msgs.PoseStamped(ros_msgs.Header(frame_id="grasp"),
                                                      ros_msgs.Pose(orientation=ros_msgs.Quaternion(0, 0, 0, 1))))
    assert ps.header.frame_id == "base" and np.allclose([ps.pose.position.x, ps.pose.position.y, ps.pose.position.z],
                                                        matrix("base", "grasp")[:3, 3])
    with pytest.raises(tf_api.LookupException, match="nowhere"):
        tr.lookupTransform("world", "nowhere", None)
    assert issubclass(tf_api.TransformException, PickbusError) and not tr.canTransform("world", "nowhere")
    with pytest.raises(tf_api.ExtrapolationException):
        tf_api.Transformer(cell=_cell(None)).lookupTransform("world", "endeffector", None)
    with pytest.raises(UnsupportedCall, match="lookupTransformFull"):
        tr.lookupTransformFull("a", None, "b", None, "world")
    with pytest.raises(NotImplementedError, match="tf.MessageFilter"):
        tf_api.unsupported("MessageFilter")
    tf_api.reset()


# -- the course clamp: a configuration the robot accepts --------------------------------------------
def test_clamped_configuration_passes_the_bridge_check_on_both_sides_of_every_joint() -> None:
    spec = spec_from_world(WORLD, 0.001)          # the sim bridge's own limits
    neutral = np.array(COURSE_NEUTRAL)
    for j in range(7):
        for side, limit in (("lower", MODEL.lower[j]), ("upper", MODEL.upper[j])):
            q = neutral.copy()
            q[j] = limit + (0.36 if side == "upper" else -0.36)
            warnings: list[str] = []
            goal = clamp_to_limits(q, MODEL.lower, MODEL.upper, warn=warnings.append)
            assert len(warnings) == 1 and f"for joint {j} violates" in warnings[0] and "Constraining" in warnings[0]
            verdict, _ = check_positions(spec, goal.tolist())
            assert verdict.ok, f"joint {j} {side}: {verdict.message}"
            assert abs(goal[j] - limit) == pytest.approx(CLAMP_MARGIN_RAD)       # as near as the robot keeps moving
            assert np.array_equal(np.delete(goal, j), np.delete(neutral, j))       # the other joints untouched
            # the move there, and the next one away from a reading just beyond the limit (encoder noise)
            v_there, _ = check_trajectory(spec, move_trajectory(neutral, goal, 0.15, MODEL), neutral)
            assert v_there.ok, f"joint {j} {side}: {v_there.message}"
            reading = goal.copy()
            reading[j] = limit + (2e-4 if side == "upper" else -2e-4)
            v_back, _ = check_trajectory(spec, move_trajectory(reading, neutral, 0.15, MODEL), reading)
            assert v_back.ok, f"joint {j} {side}: {v_back.message}"
    with pytest.raises(ValueError):
        clamp_to_limits([0.0] * 6, MODEL.lower, MODEL.upper)
