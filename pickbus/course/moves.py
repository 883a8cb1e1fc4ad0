"""The course's joint move: its duration and the trajectory the bridge follows.

The course (``franka_interface.ArmInterface.move_to_joint_positions``) moves every joint from the
current configuration to the goal in ``T = max_j(max(|dq_j| / vmax_j, 0.5)) / ratio`` seconds,
``ratio`` being ``set_arm_speed`` (default 0.15). Here that move is a quintic (minimum-jerk) profile
sampled every :data:`SAMPLE_S`, sent as one ``JointTrajectory``; it is stretched only where the
Panda's velocity or acceleration limits would be exceeded (a ratio near 1 asks for the limits
themselves over the whole move, which no smooth profile can do).
"""

from __future__ import annotations

import numpy as np

from pickbus.geometry import FloatArray
from pickbus.kin.panda import PandaModel
from pickbus.v1 import robot_pb2

__all__ = ["DEFAULT_SPEED", "MIN_SEGMENT_S", "SAMPLE_S", "course_duration", "quintic_trajectory"]

#: ``set_arm_speed``'s default ratio of the velocity limits
DEFAULT_SPEED = 0.15
#: the course's minimum time per joint before dividing by the ratio, s
MIN_SEGMENT_S = 0.5
#: spacing of the trajectory's points, s
SAMPLE_S = 0.02
#: peak speed and acceleration of the quintic s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 (per unit move and time)
_PEAK_V = 1.875
_PEAK_A = 5.7735


def course_duration(q_from: FloatArray, q_to: FloatArray, ratio: float, vmax: FloatArray) -> float:
    """``max_j(max(|dq_j| / vmax_j, 0.5)) / ratio`` in seconds."""
    per_joint = np.maximum(np.abs(np.asarray(q_to) - np.asarray(q_from)) / vmax, MIN_SEGMENT_S)
    return float(np.max(per_joint)) / ratio


def quintic_trajectory(q_from: FloatArray, q_to: FloatArray, duration_s: float, model: PandaModel,
                       margin: float = 0.95) -> tuple[robot_pb2.JointTrajectory, float]:
    """Points from ``q_from`` (not included: the bridge starts from its state) to ``q_to`` (rad) over
    ``duration_s``, stretched to stay within ``margin`` of the velocity and acceleration limits.
    Returns the trajectory and its final duration (s)."""
    dq = np.asarray(q_to, float) - np.asarray(q_from, float)
    d = np.abs(dq)
    T = float(duration_s)
    T = max(T, float(np.max(_PEAK_V * d / (margin * model.vmax))))
    T = max(T, float(np.sqrt(np.max(_PEAK_A * d / (margin * model.amax)))))
    n = max(2, int(np.ceil(T / SAMPLE_S)))
    traj = robot_pb2.JointTrajectory()
    for k in range(1, n + 1):
        tau = k / n
        s = 10 * tau**3 - 15 * tau**4 + 6 * tau**5
        ds = (30 * tau**2 - 60 * tau**3 + 30 * tau**4) / T
        traj.points.add(position=(q_from + s * dq).tolist(), velocity=(ds * dq).tolist(), time_from_start_s=tau * T)
    return traj, T
