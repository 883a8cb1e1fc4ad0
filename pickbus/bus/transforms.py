"""Conversions between numpy poses and pickbus.v1 Pose messages (quaternions wxyz in numpy)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pickbus.v1 import common_pb2

__all__ = ["pose_from_pq", "pose_from_matrix", "matrix_from_pose", "quat_wxyz_from_matrix", "matrix_from_quat_wxyz"]

Arr = npt.NDArray[np.float64]


def quat_wxyz_from_matrix(R: npt.ArrayLike) -> Arr:
    """Unit quaternion (w, x, y, z) of a 3x3 rotation matrix (w >= 0)."""
    m = np.asarray(R, dtype=float)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = np.array([0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = np.array([(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s])
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = np.array([(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s])
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = np.array([(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def matrix_from_quat_wxyz(q: npt.ArrayLike) -> Arr:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def pose_from_pq(p: npt.ArrayLike, q_wxyz: npt.ArrayLike) -> common_pb2.Pose:
    pp = np.asarray(p, dtype=float)
    qq = np.asarray(q_wxyz, dtype=float)
    return common_pb2.Pose(position=common_pb2.Vector3(x=pp[0], y=pp[1], z=pp[2]),
                           orientation=common_pb2.Quaternion(w=qq[0], x=qq[1], y=qq[2], z=qq[3]))


def pose_from_matrix(T: npt.ArrayLike) -> common_pb2.Pose:
    m = np.asarray(T, dtype=float)
    return pose_from_pq(m[:3, 3], quat_wxyz_from_matrix(m[:3, :3]))


def matrix_from_pose(pose: common_pb2.Pose) -> Arr:
    o = pose.orientation
    T = np.eye(4)
    T[:3, :3] = matrix_from_quat_wxyz([o.w, o.x, o.y, o.z])
    T[:3, 3] = [pose.position.x, pose.position.y, pose.position.z]
    return T
