"""Kinematics library of the Panda (installed as ``pickbus.services.kinematics``): pure functions,
no bus code. FK and Jacobian (:mod:`.fk`), IK solvers (:mod:`.ik`), trajectory planning and
safety checks (:mod:`.plan`), pose helpers (:mod:`.poses`), robot constants (:mod:`.panda`).
Everything is in the robot base frame (``panda_link0``), SI units."""

from .fk import FRAME_NAMES, fk_and_jacobian, fk_flange, fk_frames, fk_tcp, jacobian
from .ik import SOLVERS, BaselineIK, IKCode, IKResult, IKSolver, ProductionIK, make_solver
from .panda import NEUTRAL_Q, PandaModel
from .plan import (
    Box,
    Cylinder,
    JointTrajectory,
    PlanCode,
    PlanResult,
    SafetyCode,
    SafetyResult,
    SafetySpec,
    check_trajectory,
    plan_cartesian_line,
    plan_joint,
    plan_to_pose,
    safety_from_world,
)
from .poses import PoseIssue, check_pose, pose_error, top_down_pose, wrap_grasp_yaw

__all__ = [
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
    "check_trajectory",
    "plan_cartesian_line",
    "plan_joint",
    "plan_to_pose",
    "safety_from_world",
    "PoseIssue",
    "check_pose",
    "pose_error",
    "top_down_pose",
    "wrap_grasp_yaw",
]
