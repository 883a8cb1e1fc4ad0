"""Pose helpers: top-down grasp poses, world/base conversion, grasp yaw wrapping, pose checks.

Conventions: poses are homogeneous (4, 4) float64 matrices ``T_parent_child`` (m, rad).
Quaternions are ``(x, y, z, w)`` (the ``pickbus.v1.Quaternion`` field order).
A "top-down" TCP pose has the TCP z axis pointing along -z of the base; at yaw 0 its x axis is
the base x axis, which is the TCP orientation of the neutral pose (report eq. (9): R_z(yaw) R_down).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "R_DOWN",
    "PoseIssue",
    "PoseCheck",
    "rot_z",
    "make_pose",
    "top_down_pose",
    "wrap_grasp_yaw",
    "base_pose_in_world",
    "world_to_base",
    "base_to_world",
    "invert_pose",
    "check_pose",
    "rotation_angle",
    "pose_error",
    "quat_to_matrix",
    "matrix_to_quat",
]

F64 = NDArray[np.float64]

#: TCP orientation pointing straight down, x along base x (report: R_grab = diag(1, -1, -1)).
R_DOWN: F64 = np.diag([1.0, -1.0, -1.0])

#: Default tolerance on ||R^T R - I||_max and on the bottom row of a pose.
ORTHO_TOL = 1e-6


class PoseIssue(IntEnum):
    """Why a pose matrix was refused (maps to KIN_MALFORMED_REQUEST / NOT_FINITE / NON_ORTHONORMAL)."""

    OK = 0
    WRONG_SHAPE = 1
    NOT_FINITE = 2
    NON_ORTHONORMAL = 3


class PoseCheck(NamedTuple):
    issue: PoseIssue
    message: str

    @property
    def ok(self) -> bool:
        return self.issue == PoseIssue.OK


def rot_z(yaw: float) -> F64:
    """Rotation about z by ``yaw`` rad, (3, 3)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_pose(R: ArrayLike, p: ArrayLike) -> F64:
    """(4, 4) pose from rotation (3, 3) and translation (3,) m."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(p, dtype=np.float64)
    return T


def top_down_pose(x: float, y: float, z: float, yaw: float = 0.0) -> F64:
    """``T_base_tcp`` (4, 4) with the TCP at (x, y, z) m and its z axis pointing down, rotated by
    ``yaw`` rad about the vertical (report eq. (9)). Works the same in a world frame."""
    return make_pose(rot_z(yaw) @ R_DOWN, (x, y, z))


def wrap_grasp_yaw(theta: float) -> float:
    """Report eq. (8): the equivalent grasp yaw of a square block in [-pi/4, pi/4) rad."""
    q = math.pi / 2
    return (theta + math.pi / 4) % q - math.pi / 4


def base_pose_in_world(base_xyz: Sequence[float], base_yaw: float = 0.0) -> F64:
    """``T_world_base`` (4, 4) for a base at ``base_xyz`` m (world) turned by ``base_yaw`` rad."""
    return make_pose(rot_z(base_yaw), base_xyz)


def invert_pose(T: ArrayLike) -> F64:
    """Inverse of a rigid transform (4, 4)."""
    Ta = np.asarray(T, dtype=np.float64)
    R = Ta[:3, :3]
    return make_pose(R.T, -R.T @ Ta[:3, 3])


def world_to_base(T_world_x: ArrayLike, base_xyz: Sequence[float], base_yaw: float = 0.0) -> F64:
    """``T_base_x`` from ``T_world_x`` (4, 4); with yaw 0 this is y_base = y_world - y_robot."""
    return invert_pose(base_pose_in_world(base_xyz, base_yaw)) @ np.asarray(T_world_x, dtype=np.float64)


def base_to_world(T_base_x: ArrayLike, base_xyz: Sequence[float], base_yaw: float = 0.0) -> F64:
    """``T_world_x`` from ``T_base_x`` (4, 4)."""
    return base_pose_in_world(base_xyz, base_yaw) @ np.asarray(T_base_x, dtype=np.float64)


def check_pose(T: object, tol: float = ORTHO_TOL) -> PoseCheck:
    """Validate a pose without raising: shape (4, 4), finite, bottom row [0 0 0 1], rotation
    orthonormal with det +1 (each within ``tol``)."""
    try:
        arr = np.asarray(T, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return PoseCheck(PoseIssue.WRONG_SHAPE, f"pose is not a numeric array: {exc}")
    if arr.shape != (4, 4):
        return PoseCheck(PoseIssue.WRONG_SHAPE, f"pose must be 4x4, got shape {arr.shape}")
    rows = arr.tolist()
    if not all(map(math.isfinite, rows[0] + rows[1] + rows[2] + rows[3])):
        return PoseCheck(PoseIssue.NOT_FINITE, "pose is not finite (NaN or inf)")
    (a, b, c, _), (d, e, f, _), (g, h, i, _), last = rows
    if abs(last[0]) > tol or abs(last[1]) > tol or abs(last[2]) > tol or abs(last[3] - 1.0) > tol:
        return PoseCheck(PoseIssue.NON_ORTHONORMAL, "pose bottom row is not [0, 0, 0, 1]")
    # R^T R - I, column by column (python floats: much faster than numpy on a 3x3)
    dev = max(abs(a * a + d * d + g * g - 1.0), abs(b * b + e * e + h * h - 1.0),
              abs(c * c + f * f + i * i - 1.0), abs(a * b + d * e + g * h),
              abs(a * c + d * f + g * i), abs(b * c + e * f + h * i))
    det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g)
    if dev > tol or det <= 0.0:
        return PoseCheck(PoseIssue.NON_ORTHONORMAL,
                         f"rotation is not orthonormal with det +1 (max |R^T R - I| = {dev:.3g})")
    return PoseCheck(PoseIssue.OK, "")


def rotation_angle(Ra: ArrayLike, Rb: ArrayLike) -> float:
    """Angle (rad, [0, pi]) of the rotation taking ``Ra`` to ``Rb`` (both (3, 3)); accurate near 0."""
    D = (np.asarray(Ra, dtype=np.float64) - np.asarray(Rb, dtype=np.float64)).ravel().tolist()
    chord = math.sqrt(sum(x * x for x in D)) / (2.0 * math.sqrt(2.0))
    return 2.0 * math.asin(min(1.0, chord))


def pose_error(Ta: ArrayLike, Tb: ArrayLike) -> tuple[float, float]:
    """(position error m, rotation error rad) between two poses (4, 4)."""
    D = (np.asarray(Ta, dtype=np.float64)[:3] - np.asarray(Tb, dtype=np.float64)[:3]).tolist()
    (a, b, c, x), (d, e, f, y), (g, h, i, z) = D
    chord = math.sqrt(a * a + b * b + c * c + d * d + e * e + f * f + g * g + h * h + i * i)
    return math.sqrt(x * x + y * y + z * z), 2.0 * math.asin(min(1.0, chord / (2.0 * math.sqrt(2.0))))


def quat_to_matrix(q_xyzw: Sequence[float]) -> F64:
    """Rotation (3, 3) of a quaternion (x, y, z, w); normalised first (a zero quaternion -> NaN)."""
    x, y, z, w = (float(v) for v in q_xyzw)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if n == 0.0 or not math.isfinite(n):
        return np.full((3, 3), np.nan)
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quat(R: ArrayLike) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w), w >= 0, of a rotation matrix (3, 3)."""
    m = np.asarray(R, dtype=np.float64)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x, y, z = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x, y, z = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x, y, z = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    if w < 0:
        x, y, z, w = -x, -y, -z, -w
    return (float(x), float(y), float(z), float(w))
