"""Inverse kinematics: damped least squares on position and orientation, joint centering in the null space."""

import numpy as np

from lib.calculateFK import FK

LOWER = np.array([-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973])
UPPER = np.array([2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973])
CENTER = LOWER + (UPPER - LOWER) / 2


def rotation_error(R_target, R_current):
    """Rotation vector (base frame) taking R_current to R_target."""
    R = R_target @ R_current.T
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1.0, 1.0))
    if angle < 1e-9:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if np.linalg.norm(axis) < 1e-9:  # 180 deg: pick the axis from the diagonal
        axis = np.sqrt(np.maximum((np.diag(R) + 1) / 2, 0))
        return angle * axis
    return angle * axis / np.linalg.norm(axis)


class IK:

    def __init__(self, linear_tol=1e-4, angular_tol=1e-3, max_steps=500):
        self.fk = FK()
        self.linear_tol = linear_tol
        self.angular_tol = angular_tol
        self.max_steps = max_steps

    def jacobian(self, q):
        frames = self.fk.frames(q)
        o_e = frames[-1][:3, 3]
        J = np.zeros((6, 7))
        for i in range(7):
            z = frames[i][:3, 2]
            o = frames[i][:3, 3]
            J[:3, i] = np.cross(z, o_e - o)
            J[3:, i] = z
        return J

    def inverse(self, target, seed):
        """(q, success, steps) for the end-effector pose target (4 x 4), starting at seed."""
        q = np.array(seed, dtype=float)
        for step in range(self.max_steps):
            T = self.fk.frames(q)[-1]
            e = np.concatenate([target[:3, 3] - T[:3, 3], rotation_error(target[:3, :3], T[:3, :3])])
            if np.linalg.norm(e[:3]) < self.linear_tol and np.linalg.norm(e[3:]) < self.angular_tol:
                return q, True, step
            J = self.jacobian(q)
            lam = 0.01
            J_pinv = J.T @ np.linalg.inv(J @ J.T + lam ** 2 * np.eye(6))
            dq = J_pinv @ e + (np.eye(7) - J_pinv @ J) @ (0.5 * (CENTER - q) / (UPPER - LOWER))
            if np.max(np.abs(dq)) > 0.2:
                dq *= 0.2 / np.max(np.abs(dq))
            q = np.clip(q + dq, LOWER, UPPER)
        return q, False, self.max_steps
