"""Kinematics library of the Franka Panda: pure functions and classes, no bus code.

The services use it; it never imports a service. Modules: robot constants (:mod:`.panda`), FK and
Jacobian (:mod:`.fk`), IK solvers with a registry (:mod:`.ik`), pose helpers (:mod:`.poses`),
joint trajectories (:mod:`.trajectory`, :mod:`.plan`), straight Cartesian lines
(:mod:`.cartesian`; the strategy's damped least-squares lines and paths: :mod:`.dls_line`), contact readings (:mod:`.contact`) and trajectory safety checks (:mod:`.safety`). Generic rotation, quaternion
and yaw helpers are in :mod:`pickbus.geometry`. Everything is in the robot base frame
(``panda_link0``), SI units (m, rad, s).
"""

from .cartesian import plan_cartesian_line
from .contact import tcp_force, tcp_lag_z
from .fk import FRAME_NAMES, fk_and_jacobian, fk_flange, fk_frames, fk_tcp, jacobian
from .ik import SOLVERS, BaselineIK, IKCode, IKResult, IKSolver, ProductionIK, make_solver
from .panda import NEUTRAL_Q, PandaModel
from .plan import PlanCode, PlanResult, plan_joint, plan_to_pose
from .poses import PoseIssue, check_pose, pose_error, top_down_pose
from .safety import Box, Cylinder, SafetyCode, SafetyResult, SafetySpec, check_trajectory, safety_from_world
from .trajectory import JointTrajectory, check_limits

__all__ = [
    "tcp_force",
    "tcp_lag_z",
    "FRAME_NAMES",
    "fk_and_jacobian",
    "fk_flange",
    "fk_frames",
    "fk_tcp",
    "jacobian",
    "SOLVERS",
    "BaselineIK",
    "IKCode",
    "IKResult",
    "IKSolver",
    "ProductionIK",
    "make_solver",
    "NEUTRAL_Q",
    "PandaModel",
    "Box",
    "Cylinder",
    "JointTrajectory",
    "PlanCode",
    "PlanResult",
    "SafetyCode",
    "SafetyResult",
    "SafetySpec",
    "check_limits",
    "check_trajectory",
    "plan_cartesian_line",
    "plan_joint",
    "plan_to_pose",
    "safety_from_world",
    "PoseIssue",
    "check_pose",
    "pose_error",
    "top_down_pose",
]
