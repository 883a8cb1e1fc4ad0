"""Straight TCP lines by damped least squares, timed by a minimum-jerk profile (the strategy's lines).

:func:`dls_path` follows a sequence of TCP poses from a start configuration by damped
least-squares steps: continuous by construction (no IK branch is chosen, so no jump between
branches), and the minimum-norm step shares the q1/q3 motion near the shoulder singularity.
:func:`plan_dls_line` samples a straight line (positions linear, rotation along the geodesic) every
``step_m`` and times the joint path with a minimum-jerk profile inside a TCP speed cap and the
scaled joint velocity and acceleration limits. (:func:`.cartesian.plan_cartesian_line`, the
kinematics service's, solves IK at every sample instead and times the path near the limits.)

Frames and units: ``T_base_tcp`` 4x4 in the robot base frame, m, rad, s; joint arrays (7,) or (N, 7).
Errors: :class:`DlsLineError` with ``code`` ``"line"`` when the line leaves the reachable
workspace or the joint limits, or a step is singular.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np
import numpy.typing as npt

from pickbus.errors import CodedError
from pickbus.geometry import FloatArray, matrix_from_rotvec, rotvec_from_matrix

from .fk import fk_and_jacobian, fk_tcp
from .panda import PandaModel

__all__ = ["DlsLineError", "JointBounds", "dls_path", "line_poses", "plan_dls_line", "MAX_JOINT_STEP"]

#: rad: the largest change of a joint between two samples of a path (more: a singular path)
MAX_JOINT_STEP = 0.15


class DlsLineError(CodedError):
    """A straight line that cannot be followed (``code`` "line"; the message says why)."""


class JointBounds(NamedTuple):
    """Joint limits a path respects: positions (rad), velocities (rad/s), accelerations (rad/s^2), (7,) each."""

    lower: FloatArray
    upper: FloatArray
    velocity: FloatArray
    acceleration: FloatArray



def dls_path(q0: FloatArray, poses: Sequence[FloatArray], model: PandaModel, lower: FloatArray, upper: FloatArray,
             lam: float = 0.01) -> list[FloatArray]:
    """The joint path through ``poses`` (T_base_tcp each) by damped least-squares steps from
    ``q0``: ``[q0, q_1, ..., q_n]``, kept 1e-4 rad inside [``lower``, ``upper``]. DlsLineError when
    a pose is missed by more than 1 mm / 0.01 rad or a step exceeds :data:`MAX_JOINT_STEP`."""
    qs = [q0]
    q = q0.copy()
    for Ti in poses:
        for _ in range(6):
            T, J = fk_and_jacobian(q, model)
            e = np.concatenate([Ti[:3, 3] - T[:3, 3], rotvec_from_matrix(Ti[:3, :3] @ T[:3, :3].T)])
            if float(np.linalg.norm(e[:3])) < 2e-5 and float(np.linalg.norm(e[3:])) < 2e-4:
                break
            dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * np.eye(6), e)
            q = np.clip(q + dq, lower + 1e-4, upper - 1e-4)
        T = fk_tcp(q, model)
        if (float(np.linalg.norm(Ti[:3, 3] - T[:3, 3])) > 1e-3
                or float(np.linalg.norm(rotvec_from_matrix(Ti[:3, :3] @ T[:3, :3].T))) > 0.01):
            raise DlsLineError("line", "the straight line leaves the reachable workspace or the joint limits")
        step = float(np.max(np.abs(q - qs[-1])))
        if step > MAX_JOINT_STEP:
            raise DlsLineError("line", f"joint step {step:.2f} rad (singular path)")
        qs.append(q.copy())
    return qs


def line_poses(T0: FloatArray, T1: FloatArray, step_m: float = 0.004) -> tuple[list[FloatArray], float]:
    """The poses of a straight line from ``T0`` to ``T1`` (excluding ``T0``): positions linear,
    rotation along the geodesic, one every ``step_m`` (a rotation counts 0.1 m per rad); and the
    line's length (m)."""
    dp = T1[:3, 3] - T0[:3, 3]
    Rrel = T0[:3, :3].T @ T1[:3, :3]
    ang = math.acos(max(-1.0, min(1.0, (float(np.trace(Rrel)) - 1.0) / 2.0)))
    axis = np.array([Rrel[2, 1] - Rrel[1, 2], Rrel[0, 2] - Rrel[2, 0], Rrel[1, 0] - Rrel[0, 1]])
    na = float(np.linalg.norm(axis))
    axis = axis / na if na > 1e-9 else np.array([0.0, 0.0, 1.0])
    length = float(np.linalg.norm(dp))
    n = max(2, int(math.ceil(max(length, ang * 0.1) / step_m)) + 1)
    poses = []
    for i in range(1, n):
        s = i / (n - 1)
        Ti = np.eye(4)
        Ti[:3, :3] = T0[:3, :3] @ matrix_from_rotvec(axis * (s * ang))
        Ti[:3, 3] = T0[:3, 3] + s * dp
        poses.append(Ti)
    return poses, length


def plan_dls_line(q0: FloatArray, T_base_tcp_goal: npt.ArrayLike, model: PandaModel, bounds: JointBounds, *,
                  max_speed: float = 0.25, velocity_scale: float = 0.6, step_m: float = 0.004,
                  dt: float = 0.02) -> tuple[FloatArray, FloatArray]:
    """A straight TCP line from configuration ``q0`` to ``T_base_tcp_goal``, timed by a
    minimum-jerk profile within ``max_speed`` (m/s) and the joint limits scaled by
    ``velocity_scale`` (accelerations by half of it). Returns (times (M,) s from 0, q (M, 7)),
    sampled every ``dt`` s. DlsLineError as :func:`dls_path`."""
    T0 = fk_tcp(q0, model)
    poses, length = line_poses(T0, np.asarray(T_base_tcp_goal, float), step_m)
    Q = np.array(dls_path(q0, poses, model, bounds.lower, bounds.upper))
    n = len(Q)
    dq_ds = np.max(np.abs(np.diff(Q, axis=0)), axis=0) * (n - 1)  # (7,) rad per unit s
    vmax = bounds.velocity * velocity_scale
    amax = bounds.acceleration * velocity_scale * 0.5
    dur = max(0.15, 1.875 * length / max(1e-3, max_speed), float(np.max(1.875 * dq_ds / vmax)),
              float(np.max(np.sqrt(5.78 * dq_ds / amax))))
    m = max(2, int(math.ceil(dur / dt)) + 1)
    tau = np.linspace(0.0, 1.0, m)
    s_t = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
    grid = np.linspace(0.0, 1.0, n)
    out = np.stack([np.interp(s_t, grid, Q[:, j]) for j in range(7)], axis=1)
    return tau * dur, out
