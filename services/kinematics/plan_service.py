"""PlanRequest -> PlanResponse: the bus adapter of the planners of :mod:`pickbus.kin` (joint, pose and
Cartesian-line goals).

Safety proxies (``arm`` set): the floor is the table top; the static and goal platforms are boxes
from the table to their tops and the turntable a cylinder (from :func:`pickbus.kin.safety.safety_from_world`,
1 cm margin); with ``allow_table_contact`` the TCP and finger tips may go 3 cm below those tops
(the grasp zone). Without ``arm`` only the floor is checked.
"""

from __future__ import annotations

import math
from functools import lru_cache
from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np

from pickbus.bus.transforms import matrix_from_pose
from pickbus.kin import (IKSolver, PandaModel, PlanCode, PlanResult, SafetySpec, plan_cartesian_line, plan_joint,
                         plan_to_pose, safety_from_world)
from pickbus.v1 import kinematics_pb2 as K
from pickbus.v1 import robot_pb2



class PlanContext(Protocol):
    """What planning needs of the service (its :class:`.service.KinematicsHandlers`): the robot
    model and the IK solvers by name."""

    @property
    def model(self) -> PandaModel: ...

    @property
    def solvers(self) -> Mapping[str, IKSolver]: ...

__all__ = ["plan_request"]

_CODES: dict[PlanCode, K.KinCode.ValueType] = {
    PlanCode.OK: K.KIN_OK,
    PlanCode.MALFORMED_INPUT: K.KIN_MALFORMED_REQUEST,
    PlanCode.NOT_FINITE: K.KIN_NOT_FINITE,
    PlanCode.NON_ORTHONORMAL: K.KIN_NON_ORTHONORMAL,
    PlanCode.JOINT_LIMITS: K.KIN_JOINT_LIMITS,
    PlanCode.IK_FAILED: K.KIN_UNREACHABLE,
    PlanCode.UNSAFE: K.KIN_UNSAFE,
    PlanCode.PLANNER_ERROR: K.KIN_NO_CONVERGENCE,
    PlanCode.INTERNAL_ERROR: K.KIN_INTERNAL,
}


@lru_cache(maxsize=8)
def _safety(arm: str, grasp: bool) -> SafetySpec:
    from pickbus.world.config import load_world

    return safety_from_world(load_world(), arm, grasp_zones=grasp)


def _scale(x: float) -> float:
    return x if 0.0 < x <= 1.0 else 1.0


def plan_request(req: K.PlanRequest, handlers: PlanContext) -> K.PlanResponse:
    if req.arm and req.arm not in ("red", "blue"):
        return K.PlanResponse(code=K.KIN_MALFORMED_REQUEST, message=f"arm {req.arm!r} is not red or blue")
    if len(req.start) != 7:
        return K.PlanResponse(code=K.KIN_MALFORMED_REQUEST, message=f"start has {len(req.start)} values, expected 7")
    scalars = {"dt": req.dt, "velocity_scale": req.velocity_scale, "acceleration_scale": req.acceleration_scale,
               "max_tcp_speed": req.max_tcp_speed}
    bad = [k for k, v in scalars.items() if not math.isfinite(v)]
    if bad:  # never silently replaced by a default
        return K.PlanResponse(code=K.KIN_NOT_FINITE, message=f"{', '.join(bad)} not finite")
    safety = _safety(req.arm, req.allow_table_contact) if req.arm else SafetySpec()
    start = np.asarray(req.start, float)
    common: dict[str, Any] = dict(dt=req.dt if req.dt > 0 else 0.01, velocity_scale=_scale(req.velocity_scale),
                  acceleration_scale=_scale(req.acceleration_scale), safety=safety, model=handlers.model)
    goal = req.WhichOneof("goal")
    res: PlanResult
    if goal == "joint_goal":
        res = plan_joint(start, np.asarray(req.joint_goal.position, float),
                         [np.asarray(w.position, float) for w in req.waypoints], **common)
    elif goal == "pose_goal":
        T = matrix_from_pose(req.pose_goal)
        if req.cartesian_line:
            res = plan_cartesian_line(start, T, solver=handlers.solvers["production"],
                                      max_tcp_speed_m_s=req.max_tcp_speed or None, **common)
        else:
            res = plan_to_pose(start, T, solver=handlers.solvers["production"], **common)
    else:
        return K.PlanResponse(code=K.KIN_MALFORMED_REQUEST, message="PlanRequest needs joint_goal or pose_goal")
    out = K.PlanResponse(code=_CODES.get(res.code, K.KIN_INTERNAL), message=res.message, duration_s=res.duration_s)
    if res.ok and res.trajectory is not None:
        tr = res.trajectory
        traj = out.trajectory
        for t, q, qd in zip(tr.t, tr.q, tr.qd):
            traj.points.append(robot_pb2.JointTrajectoryPoint(position=q.tolist(), velocity=qd.tolist(),
                                                              time_from_start_s=float(t)))
    return out
