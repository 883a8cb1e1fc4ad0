"""Planning: limits on every sample, goal reached, Cartesian lines on the line, safety checks."""

from __future__ import annotations

import numpy as np
import pytest

from pickbus.kin.cartesian import plan_cartesian_line
from pickbus.kin.fk import fk_tcp
from pickbus.kin.ik import ProductionIK
from pickbus.kin.panda import PandaModel
from pickbus.kin.plan import PlanCode, plan_joint, plan_to_pose
from pickbus.kin.safety import Box, Cylinder, SafetyCode, SafetySpec, check_trajectory, safety_from_world
from pickbus.kin.trajectory import JointTrajectory
from pickbus.kin.poses import top_down_pose

MODEL = PandaModel()
HOVER = top_down_pose(0.55, 0.15, 0.325, 0.3)
GRASP = top_down_pose(0.55, 0.15, 0.225, 0.3)


def _assert_within_limits(traj: JointTrajectory, vs: float = 1.0, acc: float = 1.0) -> None:
    tol = 1e-6
    assert np.all(np.diff(traj.t) > 0)
    assert np.all(traj.q >= MODEL.lower - 1e-9) and np.all(traj.q <= MODEL.upper + 1e-9)
    assert np.all(np.abs(traj.qd) <= MODEL.vmax * vs * (1 + tol))
    assert np.all(np.abs(traj.qdd) <= MODEL.amax * acc * (1 + tol))
    # the sampled positions agree with the velocities (no hidden jumps between samples)
    fd = np.diff(traj.q, axis=0) / np.diff(traj.t)[:, None]
    assert np.all(np.abs(fd) <= MODEL.vmax * vs * (1 + 1e-3))


@pytest.fixture(scope="module")
def hover_q() -> np.ndarray:
    return ProductionIK().solve(HOVER, MODEL.neutral).q


def test_joint_plan_with_waypoints(hover_q: np.ndarray) -> None:
    wp = np.array([0.1, -0.3, 0.1, -2.0, 0.0, 1.7, 0.9])
    for blend in (False, True):
        r = plan_joint(MODEL.neutral, hover_q, [wp], dt=0.004, blend=blend)
        assert r.ok and r.code == PlanCode.OK, r.message
        tr = r.trajectory
        assert tr is not None and tr.q.shape[1] == 7 and tr.duration_s == pytest.approx(r.duration_s)
        _assert_within_limits(tr)
        assert np.allclose(tr.q[0], MODEL.neutral) and np.allclose(tr.q[-1], hover_q, atol=1e-9)
        assert np.allclose(tr.qd[-1], 0) and np.allclose(tr.qd[0], 0)
        assert np.min(np.abs(tr.q - wp).max(axis=1)) < 0.05  # passes by the waypoint


def test_joint_plan_scaled_and_moving_start(hover_q: np.ndarray) -> None:
    slow = plan_joint(MODEL.neutral, hover_q, velocity_scale=0.3, acceleration_scale=0.2, jerk_scale=0.5)
    fast = plan_joint(MODEL.neutral, hover_q)
    assert slow.ok and fast.ok and slow.duration_s > fast.duration_s
    assert slow.trajectory is not None
    _assert_within_limits(slow.trajectory, 0.3, 0.2)
    v0 = np.array([0.3, 0, 0, 0, 0, 0, -0.2])
    r = plan_joint(MODEL.neutral, hover_q, start_velocity=v0)
    assert r.ok and r.trajectory is not None and np.allclose(r.trajectory.qd[0], v0)
    _assert_within_limits(r.trajectory)


def test_joint_plan_refusals(hover_q: np.ndarray) -> None:
    assert plan_joint(MODEL.neutral, MODEL.upper + 0.1).code == PlanCode.JOINT_LIMITS
    assert plan_joint(MODEL.neutral, [0.0] * 6).code == PlanCode.MALFORMED_INPUT
    assert plan_joint([np.nan] * 7, hover_q).code == PlanCode.NOT_FINITE
    assert plan_joint(MODEL.neutral, hover_q, dt=0.0).code == PlanCode.MALFORMED_INPUT
    assert plan_joint(MODEL.neutral, hover_q, velocity_scale=1.5).code == PlanCode.MALFORMED_INPUT
    assert plan_joint(MODEL.neutral, hover_q, ["a"] * 7).code == PlanCode.MALFORMED_INPUT
    assert plan_to_pose(MODEL.neutral, top_down_pose(1.5, 0, 0.3)).code == PlanCode.IK_FAILED
    r = plan_to_pose(MODEL.neutral, HOVER)
    assert r.ok and r.trajectory is not None
    assert np.abs(fk_tcp(r.trajectory.q[-1])[:3, 3] - HOVER[:3, 3]).max() < 1e-6


def test_cartesian_descend_and_lift_stay_on_the_line(hover_q: np.ndarray) -> None:
    r = plan_cartesian_line(hover_q, GRASP, dt=0.004)
    assert r.ok, r.message
    tr = r.trajectory
    assert tr is not None
    _assert_within_limits(tr)
    T = fk_tcp(tr.q)
    p = T[:, :3, 3]
    assert np.abs(p[:, :2] - GRASP[:2, 3]).max() < 1e-3  # on the vertical line, within 1 mm
    assert np.all(np.diff(p[:, 2]) <= 1e-9)  # monotonic descent
    assert np.abs(p[-1] - GRASP[:3, 3]).max() < 1e-6
    assert np.abs(T[:, :3, :3] - GRASP[:3, :3]).max() < 1e-6  # orientation held
    # joint-space midpoints between samples also stay within 1 mm of the line
    mid = fk_tcp((tr.q[1:] + tr.q[:-1]) / 2)[:, :3, 3]
    assert np.abs(mid[:, :2] - GRASP[:2, 3]).max() < 1e-3
    lift = plan_cartesian_line(tr.q[-1], top_down_pose(0.55, 0.15, 0.375, 0.3), velocity_scale=0.5)
    assert lift.ok and lift.trajectory is not None
    _assert_within_limits(lift.trajectory, 0.5)


def test_cartesian_line_with_rotation_and_speed_cap(hover_q: np.ndarray) -> None:
    goal = top_down_pose(0.45, 0.05, 0.3, -0.2)
    r = plan_cartesian_line(hover_q, goal, max_tcp_speed_m_s=0.1)
    assert r.ok and r.trajectory is not None, r.message
    T = fk_tcp(r.trajectory.q)
    start, end = HOVER[:3, 3], goal[:3, 3]
    d = (end - start) / np.linalg.norm(end - start)
    rel = T[:, :3, 3] - start
    off_line = rel - np.outer(rel @ d, d)
    assert np.linalg.norm(off_line, axis=1).max() < 1e-3
    speed = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1) / np.diff(r.trajectory.t)
    assert speed.max() <= 0.1 * 1.01


def test_cartesian_line_refusals(hover_q: np.ndarray) -> None:
    assert plan_cartesian_line(hover_q, top_down_pose(1.2, 0.0, 0.2)).code == PlanCode.IK_FAILED
    bad = GRASP.copy()
    bad[0, 0] = np.nan
    assert plan_cartesian_line(hover_q, bad).code == PlanCode.NOT_FINITE
    bad = GRASP.copy()
    bad[:3, :3] *= 2
    assert plan_cartesian_line(hover_q, bad).code == PlanCode.NON_ORTHONORMAL
    assert plan_cartesian_line(hover_q[:6], GRASP).code == PlanCode.MALFORMED_INPUT
    still = plan_cartesian_line(hover_q, fk_tcp(hover_q))
    assert still.ok and still.trajectory is not None and still.trajectory.q.shape == (1, 7)


def test_safety_checks(hover_q: np.ndarray) -> None:
    line = plan_cartesian_line(hover_q, GRASP)
    assert line.trajectory is not None
    platform = Box((0.425, 0.025, -1.0), (0.675, 0.275, 0.2))
    spec = SafetySpec(floor_z=0.0, obstacles=(platform,), margin_m=0.0)
    assert check_trajectory(line.trajectory, spec).ok
    # with a 3 cm margin the fingers at 0.225 are too close to the 0.2 top ...
    res = check_trajectory(line.trajectory, spec, margin_m=0.03)
    assert res.code == SafetyCode.IN_OBSTACLE and res.point in ("tcp", "finger_left", "finger_right")
    # ... unless the grasp zone above the platform is explicitly allowed for the tool
    zone = Box((0.425, 0.025, 0.17), (0.675, 0.275, 1.0))
    assert check_trajectory(line.trajectory, spec, margin_m=0.03, allowed_zones=(zone,)).ok
    # below the floor / inside the turntable cylinder / bad input
    assert check_trajectory(line.trajectory, floor_z=0.3).code == SafetyCode.BELOW_FLOOR
    cyl = Cylinder((0.55, 0.15), 0.05, 0.0, 0.25)
    hit = check_trajectory(line.trajectory, obstacles=(cyl,))
    assert hit.code == SafetyCode.IN_OBSTACLE and hit.obstacle_index == 0 and hit.min_clearance_m < 0
    assert check_trajectory(np.zeros((3, 6))).code == SafetyCode.MALFORMED_INPUT
    assert check_trajectory(np.full((2, 7), np.nan)).code == SafetyCode.MALFORMED_INPUT
    # a plan through a box is refused as UNSAFE
    wall = Box((0.3, -0.2, 0.0), (0.35, 0.4, 1.0))
    r = plan_joint(MODEL.neutral, hover_q, safety=SafetySpec(obstacles=(wall,)))
    assert r.code == PlanCode.UNSAFE and not r.ok


def test_safety_from_world() -> None:
    pytest.importorskip("pickbus.world.config")
    from pickbus.world.config import load_world

    w = load_world()
    spec = safety_from_world(w, "blue", grasp_zones=True)
    assert len(spec.obstacles) == 3 and len(spec.allowed_zones) == 3
    static, goal, tt = spec.obstacles
    assert isinstance(static, Box) and isinstance(tt, Cylinder)
    assert np.allclose([(static.lo[0] + static.hi[0]) / 2, (static.lo[1] + static.hi[1]) / 2], [0.562, 0.169])
    assert np.allclose(tt.center_xy, [0.0, -0.99]) and tt.z_hi == pytest.approx(0.2)
    red = safety_from_world(w, "red")
    red_tt = red.obstacles[2]
    assert isinstance(red_tt, Cylinder)
    assert np.allclose(red_tt.center_xy, [0.0, 0.99]) and red.allowed_zones == ()
