"""``pickbus kinematics``: the kinematics service on the bus.

The maths is :mod:`pickbus.kin`; this module only maps messages to calls and codes.

Queryables (request -> response, ``pickbus.v1`` messages; every response has a KinCode):

- ``pickbus/<cell>/kinematics/fk``        FKRequest -> FKResponse (T_base_link1..7, flange, tcp)
- ``pickbus/<cell>/kinematics/jacobian``  JacobianRequest -> JacobianResponse (6x7 at the TCP)
- ``pickbus/<cell>/kinematics/ik``        IKRequest -> IKResponse (solvers: production, baseline)
- ``pickbus/<cell>/kinematics/plan``      PlanRequest -> PlanResponse (limit-checked trajectory)

Stateless and robot-independent (everything is in the robot's base frame), so one instance
serves both arms. A malformed request (NaN, wrong sizes, non-orthonormal rotation) gets an error
code and a counter, never an exception.
"""

from __future__ import annotations

import argparse
import math
from typing import Iterable, TypeAlias

import numpy as np

from pickbus.bus import keys
from pickbus.bus.transforms import pose_from_matrix
from pickbus.geometry import FloatArray, matrix_from_quat
from pickbus.kin import FRAME_NAMES, SOLVERS, IKCode, IKSolver, PandaModel, fk_frames, jacobian, make_solver
from pickbus.service import ServiceRuntime
from pickbus.settings import ServiceSettings
from pickbus.v1 import kinematics_pb2 as K

from .plan_service import plan_request

HELP = "Run the kinematics service: FK, Jacobian, IK (baseline and production solvers) and planning."

__all__ = ["KinematicsHandlers", "add_arguments", "run", "HELP"]

_IK_CODES: dict[IKCode, K.KinCode.ValueType] = {
    IKCode.OK: K.KIN_OK,
    IKCode.UNREACHABLE: K.KIN_UNREACHABLE,
    IKCode.JOINT_LIMITS: K.KIN_JOINT_LIMITS,
    IKCode.MALFORMED_POSE: K.KIN_MALFORMED_REQUEST,
    IKCode.MALFORMED_SEED: K.KIN_MALFORMED_REQUEST,
    IKCode.MAX_ITERATIONS: K.KIN_NO_CONVERGENCE,
    IKCode.TIMEOUT: K.KIN_NO_CONVERGENCE,
    IKCode.INTERNAL_ERROR: K.KIN_INTERNAL,
}


Code: TypeAlias = K.KinCode.ValueType


def _joint_vector(values: Iterable[float], model: PandaModel, what: str) -> tuple[Code, str, FloatArray]:
    q = np.asarray(list(values), dtype=float)
    if q.shape != (7,):
        return K.KIN_MALFORMED_REQUEST, f"{what}: {q.size} values, expected 7", q
    if not np.all(np.isfinite(q)):
        return K.KIN_NOT_FINITE, f"{what}: not finite", q
    return K.KIN_OK, "", q


def _target_matrix(req: K.IKRequest) -> tuple[Code, str, FloatArray]:
    p = req.target.position
    T = np.eye(4)
    T[:3, 3] = [p.x, p.y, p.z]
    if len(req.rotation_matrix):
        if len(req.rotation_matrix) != 9:
            return K.KIN_MALFORMED_REQUEST, f"rotation_matrix has {len(req.rotation_matrix)} values, expected 9", T
        T[:3, :3] = np.asarray(req.rotation_matrix, dtype=float).reshape(3, 3)
    else:
        o = req.target.orientation
        qv = np.array([o.x, o.y, o.z, o.w])
        if not np.all(np.isfinite(qv)):
            return K.KIN_NOT_FINITE, "target orientation not finite", T
        n = float(np.linalg.norm(qv))
        if abs(n - 1.0) > 1e-3:
            return K.KIN_NON_ORTHONORMAL, f"target quaternion norm {n:.4f} is not 1", T
        T[:3, :3] = matrix_from_quat(qv)
    if not np.all(np.isfinite(T)):
        return K.KIN_NOT_FINITE, "target pose not finite", T
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) < 0:
        return K.KIN_NON_ORTHONORMAL, "target rotation is not orthonormal (R^T R != I or det < 0)", T
    return K.KIN_OK, "", T


class KinematicsHandlers:
    """The service's request handlers (usable without a bus, e.g. from tests)."""

    def __init__(self, model: PandaModel | None = None) -> None:
        self.model = model or PandaModel()
        self.solvers: dict[str, IKSolver] = {name: make_solver(name, self.model) for name in SOLVERS}

    def fk(self, req: K.FKRequest) -> K.FKResponse:
        code, msg, q = _joint_vector(req.q, self.model, "q")
        if code != K.KIN_OK:
            return K.FKResponse(code=code, message=msg)
        frames = fk_frames(q, self.model)
        resp = K.FKResponse(code=K.KIN_OK, tcp=pose_from_matrix(frames[-1]))
        for name, T in zip(FRAME_NAMES, frames):
            resp.frames.add(parent_frame_id="panda_link0", child_frame_id=name, pose=pose_from_matrix(T))
        return resp

    def jacobian(self, req: K.JacobianRequest) -> K.JacobianResponse:
        code, msg, q = _joint_vector(req.q, self.model, "q")
        if code != K.KIN_OK:
            return K.JacobianResponse(code=code, message=msg)
        return K.JacobianResponse(code=K.KIN_OK, jacobian=jacobian(q, self.model).ravel().tolist())

    def ik(self, req: K.IKRequest) -> K.IKResponse:
        name = req.solver or "production"
        solver = self.solvers.get(name)
        if solver is None:
            return K.IKResponse(code=K.KIN_UNKNOWN_SOLVER, solver=name,
                                message=f"unknown solver {name!r}; valid: {', '.join(sorted(self.solvers))}")
        if not math.isfinite(req.timeout_s):
            return K.IKResponse(code=K.KIN_NOT_FINITE, message="timeout_s not finite", solver=name)
        code, msg, T = _target_matrix(req)
        if code != K.KIN_OK:
            return K.IKResponse(code=code, message=msg, solver=name)
        code, msg, seed = _joint_vector(req.seed, self.model, "seed")
        if code != K.KIN_OK:
            return K.IKResponse(code=code, message=msg, solver=name)
        res = solver.solve(T, seed, timeout_s=req.timeout_s if req.timeout_s > 0 else None)
        out = K.IKResponse(code=_IK_CODES.get(res.code, K.KIN_INTERNAL), message=res.message, solver=name,
                           iterations=res.iterations, solve_time_s=res.solve_time_s,
                           pos_err_m=res.pos_err_m if math.isfinite(res.pos_err_m) else 0.0,
                           rot_err_rad=res.rot_err_rad if math.isfinite(res.rot_err_rad) else 0.0)
        if np.all(np.isfinite(res.q)):
            out.q.extend(res.q.tolist())
        return out

    def plan(self, req: K.PlanRequest) -> K.PlanResponse:
        return plan_request(req, self)


#: the settings this verb reads (``pickbus config``)
SETTINGS = ServiceSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    ServiceSettings.add_arguments(parser)   # the bus settings only


def run(args: argparse.Namespace) -> int:
    cfg = ServiceSettings.from_args(args)
    handlers = KinematicsHandlers()
    with ServiceRuntime("kinematics", cfg) as rt:
        rt.node.queryable(keys.FK, K.FKRequest, K.FKResponse, handlers.fk)
        rt.node.queryable(keys.JACOBIAN, K.JacobianRequest, K.JacobianResponse, handlers.jacobian)
        rt.node.queryable(keys.IK, K.IKRequest, K.IKResponse, handlers.ik)
        rt.node.queryable(keys.PLAN, K.PlanRequest, K.PlanResponse, handlers.plan)
        rt.wait()
    return 0


