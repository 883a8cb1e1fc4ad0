"""pickbus.geometry: rotation vectors, quaternions in the proto's order, poses, block yaw helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pickbus.bus.transforms import matrix_from_pose, pose_from_matrix, pose_from_pq
from pickbus.geometry import (
    grasp_yaw,
    invert_pose,
    make_pose,
    matrix_from_quat,
    matrix_from_rotvec,
    quat_from_matrix,
    quat_wxyz_from_xyzw,
    quat_xyzw_from_wxyz,
    rot_z,
    rotation_angle,
    rotvec_from_matrix,
    skew,
    snap_upright,
    tilt_rad,
    up_face,
    wrap_grasp_yaw,
    yaw_error_mod90,
)


def _random_rotvecs(n: int, seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        axis = rng.normal(size=3)
        out.append(axis / np.linalg.norm(axis) * rng.uniform(0.0, math.pi))
    return out


def test_rotation_vector_round_trip_including_near_zero_and_pi() -> None:
    cases = _random_rotvecs(200, 1) + [np.array([1e-11, 0, 0]), np.array([0, 3e-8, 0]),
                                       np.array([0, 0, math.pi - 1e-8]), np.array([0.6, 0.8, 0.0]) * math.pi]
    for rv in cases:
        R = matrix_from_rotvec(rv)
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0)
        back = matrix_from_rotvec(rotvec_from_matrix(R))
        assert np.allclose(back, R, atol=1e-8), rv
        assert rotation_angle(np.eye(3), R) == pytest.approx(float(np.linalg.norm(rv)), abs=1e-7)
    v = np.array([0.3, -0.2, 0.9])
    assert np.allclose(skew(v) @ np.array([1.0, 2.0, 3.0]), np.cross(v, [1.0, 2.0, 3.0]))


def test_quaternions_are_xyzw_as_in_the_proto() -> None:
    R = rot_z(math.pi / 2)  # 90 deg about z: (0, 0, sin 45, cos 45)
    assert quat_from_matrix(R) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    msg = pose_from_matrix(make_pose(R, (1.0, 2.0, 3.0)))
    o = msg.orientation
    assert (o.x, o.y, o.z, o.w) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    assert (msg.position.x, msg.position.y, msg.position.z) == (1.0, 2.0, 3.0)
    assert quat_xyzw_from_wxyz((1.0, 2.0, 3.0, 4.0)) == (2.0, 3.0, 4.0, 1.0)
    assert quat_wxyz_from_xyzw((2.0, 3.0, 4.0, 1.0)) == (1.0, 2.0, 3.0, 4.0)
    assert np.allclose(matrix_from_pose(pose_from_pq((0, 0, 0), (0.0, 0.0, 0.0, 1.0))), np.eye(4))
    assert np.isnan(matrix_from_quat((0.0, 0.0, 0.0, 0.0))).all()
    for rv in _random_rotvecs(100, 2) + [np.array([math.pi, 0, 0]), np.array([0, math.pi, 0]), np.array([0, 0, math.pi])]:
        R = matrix_from_rotvec(rv)
        q = quat_from_matrix(R)
        assert q[3] >= 0.0 and math.isclose(math.hypot(*q), 1.0)
        assert np.allclose(matrix_from_quat(q), R, atol=1e-12)
        assert np.allclose(matrix_from_quat([-c for c in q]), R, atol=1e-12)  # q and -q: one rotation


def test_poses_invert() -> None:
    T = make_pose(matrix_from_rotvec([0.3, -0.5, 1.1]), (0.4, -0.2, 0.9))
    assert np.allclose(invert_pose(T) @ T, np.eye(4))
    assert np.allclose(T @ invert_pose(T), np.eye(4))


def test_block_helpers() -> None:
    for theta in np.linspace(-3 * math.pi, 3 * math.pi, 97):
        w = wrap_grasp_yaw(float(theta))
        assert -math.pi / 4 <= w < math.pi / 4
        assert math.isclose(math.cos(4 * w), math.cos(4 * theta), abs_tol=1e-9)  # same mod pi/2
    # a cube lying with its +y face up (rotated 90 deg about x), turned 0.3 rad about the vertical
    R = rot_z(0.3) @ matrix_from_rotvec([math.pi / 2, 0.0, 0.0])
    assert up_face(R) == "+y" and tilt_rad(R) < 1e-9
    assert grasp_yaw(R) == pytest.approx(0.3)
    assert grasp_yaw(rot_z(0.3 + math.pi / 2)) == pytest.approx(0.3)
    assert yaw_error_mod90(rot_z(0.1), rot_z(0.1 + math.pi)) == pytest.approx(0.0, abs=1e-12)
    tilted = matrix_from_rotvec([0.05, -0.03, 0.0]) @ R
    assert tilt_rad(tilted) == pytest.approx(math.hypot(0.05, 0.03), abs=1e-3)
    snapped = snap_upright(tilted)
    assert up_face(snapped) == "+y" and tilt_rad(snapped) < 1e-9
    assert np.allclose(snapped.T @ snapped, np.eye(3), atol=1e-12)
