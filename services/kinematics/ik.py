"""Inverse kinematics of the Panda TCP: one interface, two solvers, a registry.

* :class:`BaselineIK` - the report's method (section 2.1): gradient steps
  ``dq = alpha J+ e + (I - J+ J) b`` with the right pseudo-inverse ``J+ = J^T (J J^T)^-1`` and
  the course's joint-centering task ``b = -rate * 2 (q - center) / (upper - lower)``, clipped to
  the joint limits, stopped (as the course's ``IK_position_null``) when ``|dq| < min_step`` or
  after ``max_steps``.
* :class:`ProductionIK` - closed-form Panda IK with ``q7`` as the free parameter (up to 8
  branches per ``q7``): ``q7`` swept, then refined, to minimise distance to the seed plus joint
  centering; damped least squares (joint-clamped, random restarts) as a fallback.

Every ``solve`` takes ``T_base_tcp`` (4, 4) and a seed (7,) and returns an :class:`IKResult`;
bad input gives an error code, never an exception.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from enum import IntEnum
from typing import ClassVar, NamedTuple, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from pickbus.errors import ConfigError

from .fk import DEFAULT_MODEL, fk_and_jacobian, fk_tcp, jacobian
from .panda import DOF, PandaModel
from .poses import ORTHO_TOL, check_pose, pose_error

__all__ = [
    "IKCode",
    "IKResult",
    "IKSolver",
    "BaselineIK",
    "ProductionIK",
    "SOLVERS",
    "make_solver",
    "analytic_ik",
]

F64 = NDArray[np.float64]


class IKCode(IntEnum):
    """Outcome of an IK request."""

    OK = 0
    UNREACHABLE = 1  # outside the workspace (no solution even ignoring joint limits)
    JOINT_LIMITS = 2  # solutions exist only outside the joint limits
    MALFORMED_POSE = 3  # wrong shape, NaN/inf, or non-orthonormal rotation
    MALFORMED_SEED = 4  # wrong shape or NaN/inf
    MAX_ITERATIONS = 5  # iterative solver ran out of iterations
    TIMEOUT = 6  # time budget exhausted
    INTERNAL_ERROR = 7  # a bug: the message has the exception


class IKResult(NamedTuple):
    """Answer of :meth:`IKSolver.solve`.

    ``q`` (7,) rad: the solution when ``ok``; otherwise the solver's closest guess (inside the
    limits), or all NaN for malformed input. ``pos_err_m`` / ``rot_err_rad``: residual between
    ``FK(q)`` and the target (NaN for malformed input). ``solve_time_s``: wall time of the call.
    """

    ok: bool
    code: IKCode
    q: F64
    pos_err_m: float
    rot_err_rad: float
    iterations: int
    solve_time_s: float
    message: str


class _Attempt(NamedTuple):
    code: IKCode
    q: F64
    iterations: int
    message: str
    residual: tuple[float, float] | None = None  # (m, rad) of FK(q) if the solver computed it


def _nan_q() -> F64:
    return np.full(DOF, np.nan)


class IKSolver(ABC):
    """Common interface: validation, reach pre-check, timing, residual, never-raise wrapper.

    ``pos_tol_m`` / ``rot_tol_rad``: residual a solution must reach to be ``ok``.
    ``timeout_s``: default time budget of one solve (``solve(..., timeout_s=)`` overrides).
    ``ortho_tol``: accepted max |R^T R - I| of the target rotation.
    Instances hold configuration only, so one instance may serve several threads.
    """

    name: ClassVar[str] = ""

    def __init__(self, model: PandaModel = DEFAULT_MODEL, *, pos_tol_m: float = 1e-4,
                 rot_tol_rad: float = 1e-3, timeout_s: float = 1.0, ortho_tol: float = ORTHO_TOL) -> None:
        self.model = model
        self.pos_tol_m = float(pos_tol_m)
        self.rot_tol_rad = float(rot_tol_rad)
        self.timeout_s = float(timeout_s)
        self.ortho_tol = float(ortho_tol)
        a, d = model.dh_a, model.dh_d
        self._shoulder_z = d[0]
        #: farthest the link7 origin can be from the shoulder, m (straight arm + a7 offset).
        self._reach_max = math.hypot(a[3], d[2]) + math.hypot(a[4], d[4]) + abs(a[6])

    def solve(self, T_base_tcp_target: ArrayLike, q_seed: ArrayLike, *,
              timeout_s: float | None = None) -> IKResult:
        """Joint angles (7,) rad putting the TCP at ``T_base_tcp_target`` (4, 4), near ``q_seed``.

        Never raises; see :class:`IKCode` for the failure codes. A seed outside the joint limits
        is clipped into them (not an error). ``timeout_s`` <= 0 or None: the solver default.
        """
        t0 = time.perf_counter()
        try:
            return self._solve_checked(T_base_tcp_target, q_seed, timeout_s, t0)
        except Exception as exc:  # noqa: BLE001 - the contract is "never raise"
            return IKResult(False, IKCode.INTERNAL_ERROR, _nan_q(), math.nan, math.nan, 0,
                            time.perf_counter() - t0, f"internal error: {type(exc).__name__}: {exc}")

    def _fail(self, code: IKCode, msg: str, t0: float) -> IKResult:
        return IKResult(False, code, _nan_q(), math.nan, math.nan, 0, time.perf_counter() - t0, msg)

    def _solve_checked(self, T_in: ArrayLike, seed_in: ArrayLike, timeout_s: float | None,
                       t0: float) -> IKResult:
        chk = check_pose(T_in, self.ortho_tol)
        if not chk.ok:
            return self._fail(IKCode.MALFORMED_POSE, chk.message, t0)
        try:
            sl = np.asarray(seed_in, dtype=np.float64).reshape(-1).tolist()
        except (TypeError, ValueError):
            return self._fail(IKCode.MALFORMED_SEED, "seed is not numeric", t0)
        if len(sl) != DOF or not all(map(math.isfinite, sl)):
            return self._fail(IKCode.MALFORMED_SEED, "seed must be 7 finite joint angles (rad)", t0)
        m = self.model
        lo, hi = m.q_lower, m.q_upper
        seed = np.array([min(max(x, lo[j]), hi[j]) for j, x in enumerate(sl)])
        T = np.asarray(T_in, dtype=np.float64)
        T_flange = T @ m.T_tcp_flange
        (_, _, zx, px), (_, _, zy, py), (_, _, zz, pz) = T_flange[:3].tolist()
        fd = m.flange_d_m
        dist = math.sqrt((px - fd * zx) ** 2 + (py - fd * zy) ** 2 + (pz - fd * zz - self._shoulder_z) ** 2)
        if dist > self._reach_max + 1e-9:
            perr, rerr = pose_error(fk_tcp(seed, m), T)
            return IKResult(False, IKCode.UNREACHABLE, seed, perr, rerr, 0, time.perf_counter() - t0,
                            f"target out of reach: link7 origin {dist:.3f} m from the shoulder "
                            f"(max {self._reach_max:.3f} m)")
        budget = self.timeout_s if timeout_s is None or timeout_s <= 0 else float(timeout_s)
        att = self._solve(T, T_flange, seed, t0 + budget)
        q = att.q
        ql = q.tolist()
        if not all(map(math.isfinite, ql)):
            q, att = seed, att._replace(residual=None)
        elif att.residual is None or not all(lo[j] <= x <= hi[j] for j, x in enumerate(ql)):
            q, att = np.minimum(np.maximum(q, m.lower), m.upper), att._replace(residual=None)
        perr, rerr = att.residual if att.residual is not None else pose_error(fk_tcp(q, m), T)
        code, msg = att.code, att.message
        if code == IKCode.OK and (perr > self.pos_tol_m or rerr > self.rot_tol_rad):
            code, msg = IKCode.INTERNAL_ERROR, f"solution fails its own check ({perr:.2e} m, {rerr:.2e} rad)"
        return IKResult(code == IKCode.OK, code, q, perr, rerr, att.iterations,
                        time.perf_counter() - t0, msg)

    @abstractmethod
    def _solve(self, T_tcp: F64, T_flange: F64, seed: F64, deadline: float) -> _Attempt:
        """Solve a validated request; ``seed`` is inside the limits; ``deadline`` is perf_counter()."""


def _twist_error(T_cur: F64, T_tgt: F64) -> F64:
    """Course ``displacement_and_axis``: [target - current position; R_cur vee(skew(R_cur^T R_tgt))]."""
    e = np.empty(6)
    e[:3] = T_tgt[:3, 3] - T_cur[:3, 3]
    Rc = T_cur[:3, :3]
    R = Rc.T @ T_tgt[:3, :3]
    e[3:] = Rc @ (0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]))
    return e


class BaselineIK(IKSolver):
    """The report's gradient IK with null-space joint centering (section 2.1), joint-clipped.

    ``alpha``: step size on the primary task; ``center_rate``: gain of the course's centering
    task; ``max_steps`` / ``min_step``: the course's termination rule (iterate until the step is
    tiny). ``early_stop=True`` stops as soon as the tolerances are met instead (not the report's
    rule; offered so benchmarks can compare fairly). Tolerances: the course's 1e-4 m, 1e-3 rad.
    """

    name = "baseline"

    def __init__(self, model: PandaModel = DEFAULT_MODEL, *, alpha: float = 0.5,
                 center_rate: float = 0.5, max_steps: int = 500, min_step: float = 1e-5,
                 early_stop: bool = False, pos_tol_m: float = 1e-4, rot_tol_rad: float = 1e-3,
                 timeout_s: float = 1.0) -> None:
        super().__init__(model, pos_tol_m=pos_tol_m, rot_tol_rad=rot_tol_rad, timeout_s=timeout_s)
        self.alpha = float(alpha)
        self.center_rate = float(center_rate)
        self.max_steps = int(max_steps)
        self.min_step = float(min_step)
        self.early_stop = bool(early_stop)

    def _solve(self, T_tcp: F64, T_flange: F64, seed: F64, deadline: float) -> _Attempt:
        m = self.model
        lo, hi, center, span = m.lower, m.upper, m.center, m.upper - m.lower
        q = seed.copy()
        eye = np.eye(DOF)
        steps = 0
        while True:
            T_cur, J = fk_and_jacobian(q, m)
            if self.early_stop:
                perr, rerr = pose_error(T_cur, T_tcp)
                if perr <= self.pos_tol_m and rerr <= self.rot_tol_rad:
                    break
            e = _twist_error(T_cur, T_tcp)
            J_pinv = J.T @ np.linalg.inv(J @ J.T)  # right pseudo-inverse J^T (J J^T)^-1
            b = -self.center_rate * 2.0 * (q - center) / span
            dq = self.alpha * (J_pinv @ e) + (eye - J_pinv @ J) @ b
            if steps >= self.max_steps or float(np.linalg.norm(dq)) < self.min_step:
                break
            if time.perf_counter() > deadline:
                return _Attempt(IKCode.TIMEOUT, q, steps, f"time budget exhausted after {steps} steps")
            q = np.minimum(np.maximum(q + dq, lo), hi)
            steps += 1
        perr, rerr = pose_error(T_cur, T_tcp)
        if perr <= self.pos_tol_m and rerr <= self.rot_tol_rad:
            return _Attempt(IKCode.OK, q, steps, "", (perr, rerr))
        if steps >= self.max_steps:
            return _Attempt(IKCode.MAX_ITERATIONS, q, steps,
                            f"no convergence in {steps} steps ({perr:.2e} m, {rerr:.2e} rad)", (perr, rerr))
        at_limit = bool(np.any((q <= lo + 1e-9) | (q >= hi - 1e-9)))
        code = IKCode.JOINT_LIMITS if at_limit else IKCode.UNREACHABLE
        return _Attempt(code, q, steps, f"stuck at {perr:.2e} m, {rerr:.2e} rad"
                        + (" against a joint limit" if at_limit else ""), (perr, rerr))


# ---------------------------------------------------------------------------------------------
# Closed-form IK with q7 as the free parameter.
# ---------------------------------------------------------------------------------------------

_PANDA_ALPHA = (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2)


def _is_panda_structure(model: PandaModel) -> bool:
    """The closed form needs the Panda's axis structure (any link lengths)."""
    a, d = model.dh_a, model.dh_d
    zero = (a[0], a[1], a[2], a[5], d[1], d[3], d[5], d[6])
    return (all(abs(x - y) < 1e-12 for x, y in zip(model.dh_alpha, _PANDA_ALPHA))
            and all(abs(x) < 1e-12 for x in zero))


def analytic_ik(T_base_flange: F64, q7: ArrayLike, q1_singular: float = 0.0,
                model: PandaModel = DEFAULT_MODEL) -> F64:
    """All closed-form solutions for each given ``q7``, ignoring joint limits except for picking
    the representation of q6 inside its range.

    T_base_flange: (4, 4). q7: (G,) rad. Returns (G, 8, 7) rad; a branch without a real
    solution is NaN. Branch index = 4 * elbow(q4 root) + 2 * wrist(q6 root) + shoulder(sign q2).
    ``q1_singular`` is used for q1 when the upper arm is vertical (q2 = 0, only q1 + q3 fixed).

    Geometry: the wrist centre W (joint 5 and 6 axes meet) is ``a7`` behind link7's origin
    along x6; |shoulder - W| fixes q4 (two roots); the forearm axis z5 (perpendicular to z6)
    must make with (shoulder - W) the in-plane angle that q4 implies, which fixes q6 (two
    roots); that gives the link4 frame, hence q1..q3 (two shoulder signs) and q5.
    """
    a, d = model.dh_a, model.dh_d
    a3, a4, a7, d1, d3, d5 = a[3], a[4], a[6], d[0], d[2], d[4]
    q7a = np.asarray(q7, dtype=np.float64).reshape(-1)
    G = q7a.shape[0]
    R = T_base_flange[:3, :3]
    o7 = T_base_flange[:3, 3] - model.flange_d_m * R[:, 2]
    cs = np.empty((G, 2))
    cs[:, 0] = np.cos(q7a)
    cs[:, 1] = np.sin(q7a)
    # [x6 | z6] = [c7 s7] @ [[r0, r1], [-r1, r0]]   (columns r_i of R_base_link7)
    M = np.empty((2, 6))
    M[0, :3], M[1, :3], M[0, 3:], M[1, 3:] = R[:, 0], -R[:, 1], R[:, 1], R[:, 0]
    xz6 = cs @ M
    x6, z6 = xz6[:, :3], xz6[:, 3:]
    y6 = -R[:, 2]  # independent of q7: R_67^T e_y = -e_z
    v = a7 * x6 + (np.array([0.0, 0.0, d1]) - o7)  # shoulder - wrist, (G, 3)
    vv = np.einsum("gi,gi->g", v, v)
    v6x = np.einsum("gi,gi->g", v, x6)
    v6y = v @ y6
    K0 = a3 * a3 + d3 * d3 + a4 * a4 + d5 * d5
    Kc, Ks = 2 * (a3 * a4 + d3 * d5), 2 * (d3 * a4 - a3 * d5)
    phi, Rk = math.atan2(Ks, Kc), math.hypot(Kc, Ks)
    with np.errstate(invalid="ignore", divide="ignore"):
        ac4 = np.arccos((vv - K0) * (1.0 / Rk))  # NaN when out of reach
        q4 = np.outer(ac4, (-1.0, 1.0)) + phi  # (G, 2)
        q4 = np.where(q4 < -math.pi, q4 + 2 * math.pi, q4)
        c4, s4 = np.cos(q4), np.sin(q4)
        vx4 = -a3 * c4 - d3 * s4 - a4  # components of v in the link4 frame
        k = a3 * s4 - d3 * c4 - d5
        ac6 = np.arccos(k / np.hypot(v6x, v6y)[:, None])  # (G, 2)
        q6 = ac6[..., None] * (-1.0, 1.0) + np.arctan2(v6x, v6y)[:, None, None]  # (G, 2, 2)
        q6 = np.where(q6 > math.pi, q6 - 2 * math.pi, q6)
        q6 = np.where(q6 < -math.pi, q6 + 2 * math.pi, q6)
        q6 = np.where(q6 < model.q_lower[5], q6 + 2 * math.pi, q6)
        s6, c6 = np.sin(q6)[..., None], np.cos(q6)[..., None]
        x6e = x6[:, None, None, :]
        y4 = s6 * x6e + c6 * y6  # = z5, (G, 2, 2, 3)
        x4 = (v[:, None, None, :] - k[:, :, None, None] * y4) / vx4[:, :, None, None]
        # z4 . z6 = det[x4, y4, z6] = x4 . (y4 x z6) = x4 . (c6 x6 - s6 y6)
        w = c6 * x6e - s6 * y6
        z6e = z6[:, None, None, :]
        q5 = np.arctan2(np.sum(x4 * z6e, axis=-1), np.sum(x4 * w, axis=-1))  # (G, 2, 2)
        z4z = x4[..., 0] * y4[..., 1] - x4[..., 1] * y4[..., 0]
        c4e, s4e = c4[:, :, None], s4[:, :, None]
        x3z = c4e * x4[..., 2] - s4e * y4[..., 2]
        z3 = s4e[..., None] * x4 + c4e[..., None] * y4
        q2 = np.arccos(np.clip(z3[..., 2], -1.0, 1.0))
        q1 = np.arctan2(z3[..., 1], z3[..., 0])
        q3 = np.arctan2(-z4z, -x3z)
        sing = np.abs(np.sin(q2)) < 1e-9
        if np.any(sing):  # upper arm vertical: only q1 + q3 is determined
            x3 = c4e[..., None] * x4 - s4e[..., None] * y4
            q3s = np.arctan2(x3[..., 1], x3[..., 0]) - q1_singular
            q3s = (q3s + math.pi) % (2 * math.pi) - math.pi
            q1 = np.where(sing, q1_singular, q1)
            q3 = np.where(sing, q3s, q3)
    out = np.empty((G, 2, 2, 2, DOF))
    out[..., 0, 0] = q1
    out[..., 1, 0] = np.where(sing, q1, q1 - np.copysign(math.pi, q1))
    out[..., 0, 1] = q2
    out[..., 1, 1] = -q2
    out[..., 0, 2] = q3
    out[..., 1, 2] = np.where(sing, q3, q3 - np.copysign(math.pi, q3))
    out[..., 3] = q4[:, :, None, None]
    out[..., 4] = q5[..., None]
    out[..., 5] = q6[..., None]
    out[..., 6] = q7a[:, None, None, None]
    return out.reshape(G, 8, DOF)


class _Frame(NamedTuple):
    """Scalars of one target used by the scalar closed form: link7 axes and origin, base frame."""

    r: tuple[float, float, float, float, float, float, float, float, float]  # R row-major
    o7: tuple[float, float, float]


def _frame(T_base_flange: F64, model: PandaModel) -> _Frame:
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = T_base_flange[:3].tolist()
    fd = model.flange_d_m
    return _Frame((r00, r01, r02, r10, r11, r12, r20, r21, r22), (px - fd * r02, py - fd * r12, pz - fd * r22))


def _cf_consts(model: PandaModel) -> tuple[float, ...]:
    """(a3, a4, a7, d1, d3, d5, K0, Rk, phi, q6_lower): |shoulder - wrist|^2 = K0 + Rk cos(q4 - phi)."""
    k = model.derived.get("ik_cf")
    if k is None:
        k = model.derived["ik_cf"] = _build_cf_consts(model)
    return k


def _build_cf_consts(model: PandaModel) -> tuple[float, ...]:
    a, d = model.dh_a, model.dh_d
    a3, a4, a7, d1, d3, d5 = a[3], a[4], a[6], d[0], d[2], d[4]
    Kc, Ks = 2 * (a3 * a4 + d3 * d5), 2 * (d3 * a4 - a3 * d5)
    K0 = a3 * a3 + d3 * d3 + a4 * a4 + d5 * d5
    return (a3, a4, a7, d1, d3, d5, K0, math.hypot(Kc, Ks), math.atan2(Ks, Kc), model.q_lower[5])


def _closed_form_q7(F: _Frame, q7: float, q1_singular: float, model: PandaModel,
                    only: int = -1) -> list[list[float] | None]:
    """Scalar twin of :func:`analytic_ik` at one q7: the 8 branches (joint lists, rad, or None
    without a real solution), or just branch ``only`` (a one-element list) if ``only >= 0``."""
    a3, a4, a7, d1, d3, d5, K0, Rk, phi, lo6 = _cf_consts(model)
    r00, r01, r02, r10, r11, r12, r20, r21, r22 = F.r
    c7, s7 = math.cos(q7), math.sin(q7)
    x60, x61, x62 = c7 * r00 - s7 * r01, c7 * r10 - s7 * r11, c7 * r20 - s7 * r21
    z60, z61, z62 = s7 * r00 + c7 * r01, s7 * r10 + c7 * r11, s7 * r20 + c7 * r21
    y60, y61, y62 = -r02, -r12, -r22
    v0, v1, v2 = a7 * x60 - F.o7[0], a7 * x61 - F.o7[1], a7 * x62 + d1 - F.o7[2]
    n = 8 if only < 0 else 1
    x = (v0 * v0 + v1 * v1 + v2 * v2 - K0) / Rk
    if not -1.0 <= x <= 1.0:
        return [None] * n
    ac4 = math.acos(x)
    v6x = v0 * x60 + v1 * x61 + v2 * x62
    v6y = v0 * y60 + v1 * y61 + v2 * y62
    rho = math.hypot(v6x, v6y)
    psi = math.atan2(v6x, v6y)
    out: list[list[float] | None] = []
    for e in (0, 1):
        if only >= 0 and (only >> 2) != e:
            continue
        q4 = phi + (ac4 if e else -ac4)
        if q4 < -math.pi:
            q4 += 2 * math.pi
        c4, s4 = math.cos(q4), math.sin(q4)
        vx4 = -a3 * c4 - d3 * s4 - a4
        k = a3 * s4 - d3 * c4 - d5
        if rho == 0.0 or not -1.0 <= k / rho <= 1.0:
            out += [None] * (4 if only < 0 else 1)
            continue
        ac6 = math.acos(k / rho)
        for w in (0, 1):
            if only >= 0 and ((only >> 1) & 1) != w:
                continue
            q6 = psi + (ac6 if w else -ac6)
            if q6 > math.pi:
                q6 -= 2 * math.pi
            elif q6 < -math.pi:
                q6 += 2 * math.pi
            if q6 < lo6:
                q6 += 2 * math.pi
            s6, c6 = math.sin(q6), math.cos(q6)
            y40, y41, y42 = s6 * x60 + c6 * y60, s6 * x61 + c6 * y61, s6 * x62 + c6 * y62
            x40, x41, x42 = (v0 - k * y40) / vx4, (v1 - k * y41) / vx4, (v2 - k * y42) / vx4
            q5 = math.atan2(x40 * z60 + x41 * z61 + x42 * z62,
                            x40 * (c6 * x60 - s6 * y60) + x41 * (c6 * x61 - s6 * y61)
                            + x42 * (c6 * x62 - s6 * y62))
            z30, z31, z32 = s4 * x40 + c4 * y40, s4 * x41 + c4 * y41, s4 * x42 + c4 * y42
            q2 = math.acos(max(-1.0, min(1.0, z32)))
            if math.sin(q2) < 1e-9:  # upper arm vertical: only q1 + q3 is determined
                q1 = q1_singular
                q3 = math.atan2(c4 * x41 - s4 * y41, c4 * x40 - s4 * y40) - q1
                q3 = (q3 + math.pi) % (2 * math.pi) - math.pi
                sol = [q1, q2, q3, q4, q5, q6, q7]
                flip = sol
            else:
                q1 = math.atan2(z31, z30)
                q3 = math.atan2(-(x40 * y41 - x41 * y40), -(c4 * x42 - s4 * y42))
                sol = [q1, q2, q3, q4, q5, q6, q7]
                flip = [q1 - math.copysign(math.pi, q1), -q2, q3 - math.copysign(math.pi, q3), q4, q5, q6, q7]
            if only < 0:
                out.append(sol)
                out.append(flip)
            else:
                out.append(flip if only & 1 else sol)
    return out


class ProductionIK(IKSolver):
    """Closed-form IK with q7 as the free parameter, optimised; damped least squares fallback.

    Selection cost of a candidate q inside the limits (lower is better):
    ``|q - seed|^2 + w_center * sum(((q - center) / half_range)^2)
    + w_margin * sum(max(0, 1 - dist_to_limit / margin_rad)^2)``.

    1. Seed-local search (plain floats, ~0.1 ms): the 8 branches at the seed's q7 (or, if none
       is inside the limits there, at the seed's q7 turned by the target's yaw and azimuth);
       on the cheapest branch a line search in q7 (doubling walk, then ``refine_rounds``
       parabolic steps down to ``q7_tol``). Accepted if the minimum is bracketed (or bounded by
       a limit), joints 1-6 moved at most ``local_max_rad`` each and the cost is at most
       ``local_max_cost``. Near the shoulder singularity a few Newton steps along the
       self-motion (:meth:`_polish`) follow.
    2. Otherwise a global sweep: all branches at ``n_q7`` values of q7 (vectorised numpy), the
       best refined by the same line search; ``dense_q7`` values if nothing was inside the limits.
    3. Otherwise DLS from the seed and ``restarts`` random configurations within ``timeout_s``.
    Tolerances: 1e-6 m, 1e-5 rad (the closed form reaches ~1e-12). UNREACHABLE means no real
    solution at any q7 in [-pi, pi]; JOINT_LIMITS that solutions exist only outside the limits.
    """

    name = "production"

    def __init__(self, model: PandaModel = DEFAULT_MODEL, *, n_q7: int = 48, refine_rounds: int = 4,
                 dense_q7: int = 720, w_center: float = 0.05, w_margin: float = 1.0,
                 margin_rad: float = 0.05, local: bool = True, local_max_rad: float = 1.5,
                 local_max_cost: float = 3.0, q7_tol: float = 5e-4, polish_sin_q2: float = 0.3,
                 polish_steps: int = 4, polish_trigger: float = 0.04,
                 restarts: int = 12, dls_iters: int = 60, pos_tol_m: float = 1e-6,
                 rot_tol_rad: float = 1e-5, timeout_s: float = 0.05, rng_seed: int = 0) -> None:
        super().__init__(model, pos_tol_m=pos_tol_m, rot_tol_rad=rot_tol_rad, timeout_s=timeout_s)
        self.analytic = _is_panda_structure(model)
        lo7, hi7 = model.q_lower[6], model.q_upper[6]
        inset = 1e-4  # keep the swept q7 strictly inside its limits
        self._grid = np.linspace(lo7 + inset, hi7 - inset, max(3, int(n_q7)))
        self._dense = np.linspace(lo7 + inset, hi7 - inset, max(3, int(dense_q7)))
        self.refine_rounds = int(refine_rounds)
        self.w_center, self.w_margin, self.margin_rad = float(w_center), float(w_margin), float(margin_rad)
        self.local, self.local_max_rad = bool(local), float(local_max_rad)
        self.local_max_cost = float(local_max_cost)
        self.q7_tol = float(q7_tol)  # rad: parabolic refinement stops on a smaller q7 step
        self.polish_sin_q2, self.polish_steps = float(polish_sin_q2), int(polish_steps)
        self.polish_trigger = float(polish_trigger)  # rad^2: -(q1 - s1)(q3 - s3) above this
        self.restarts, self.dls_iters = int(restarts), int(dls_iters)
        self.rng_seed = int(rng_seed)  # restarts are drawn per call: instances are stateless
        half = (model.upper - model.lower) / 2
        self._wc = self.w_center / (half * half)  # (7,) centering weight per joint
        self._quad = 1.0 + self._wc  # cost = Q^2 @ quad - Q @ lin(seed) + const(seed)
        self._wm = np.full(DOF, self.w_margin)
        mr = self.margin_rad
        self._inv_margin = 1.0 / mr
        self._joint_consts = tuple((lo, hi, c, wc, lo + mr, hi - mr) for lo, hi, c, wc in zip(
            model.q_lower, model.q_upper, model.center.tolist(), self._wc.tolist()))

    # -- scoring ------------------------------------------------------------------------------
    def _costs(self, Q: F64, seed: F64) -> F64:
        """Selection cost (K,) of candidates Q (K, 7); +inf outside the limits or NaN."""
        m = self.model
        lin = 2.0 * (seed + self._wc * m.center)
        const = float(seed @ seed + (self._wc * m.center) @ m.center)
        with np.errstate(invalid="ignore"):
            viol = np.maximum(m.lower - Q, Q - m.upper)  # (K, 7): -distance to the nearest limit
            pen = np.maximum(1.0 + viol * (1.0 / self.margin_rad), 0.0)
            cost = (Q * Q) @ self._quad - Q @ lin + (pen * pen) @ self._wm + const
            bad = ~(viol.max(axis=1) <= 0.0)
        cost[bad] = np.inf
        return cost

    def _cost1(self, q: list[float] | None, seed: list[float]) -> float:
        """Selection cost of one candidate (scalar twin of :meth:`_costs`)."""
        if q is None:
            return math.inf
        total = 0.0
        for x, s, (lo, hi, c, wc, lo_m, hi_m) in zip(q, seed, self._joint_consts):
            if x < lo_m:  # inside the margin band near a limit (or beyond it)
                if x < lo:
                    return math.inf
                p = (lo_m - x) * self._inv_margin
                total += self.w_margin * p * p
            elif x > hi_m:
                if x > hi:
                    return math.inf
                p = (x - hi_m) * self._inv_margin
                total += self.w_margin * p * p
            total += (x - s) * (x - s) + wc * (x - c) * (x - c)
        return total

    def selection_cost(self, q: ArrayLike, seed: ArrayLike) -> float:
        """The cost this solver minimises among exact solutions (see the class docstring):
        rad^2, +inf outside the joint limits. q, seed: (7,) rad."""
        return self._cost1(np.asarray(q, dtype=np.float64).tolist(), np.asarray(seed, dtype=np.float64).tolist())

    # -- seed-local search -----------------------------------------------------------------------
    def _line_search(self, F: _Frame, seed: list[float], b: int, xb: float, fb: float,
                     qb: list[float] | None, h: float, rounds: int
                     ) -> tuple[list[float] | None, float, int, bool]:
        """Minimise the cost over q7 on branch ``b`` from (xb, fb, qb): walk downhill with a
        doubling step until bracketed, then successive parabolic interpolation.
        Returns (best q, its cost, evaluations, whether an interior minimum was bracketed)."""
        m = self.model
        lo7, hi7 = m.q_lower[6], m.q_upper[6]

        def f(x: float) -> tuple[float, list[float] | None]:
            if not lo7 <= x <= hi7:
                return math.inf, None
            q = _closed_form_q7(F, x, seed[0], m, b)[0]
            return self._cost1(q, seed), q

        evals = 0

        def probe(x: float, xm: float) -> tuple[float, float, list[float] | None]:
            """f at x; if infeasible but inside the q7 limits, halve the way back toward xm."""
            nonlocal evals
            fx, qx = f(x)
            evals += 1
            for _ in range(2):
                if math.isfinite(fx) or not lo7 <= x <= hi7:
                    break
                x = 0.5 * (x + xm)
                fx, qx = f(x)
                evals += 1
            return x, fx, qx

        xa, fa, qa = probe(xb - h, xb)
        xc, fc, qc = probe(xb + h, xb)
        for _ in range(5):  # walk downhill with a doubling step until the minimum is bracketed
            if fa >= fb and fc >= fb:
                break
            if fa < fc:
                step = 2.0 * (xb - xa)
                xc, fc, qc, xb, fb, qb = xb, fb, qb, xa, fa, qa
                xa, fa, qa = probe(xb - step, xb)
            else:
                step = 2.0 * (xc - xb)
                xa, fa, qa, xb, fb, qb = xb, fb, qb, xc, fc, qc
                xc, fc, qc = probe(xb + step, xb)
        if not (fa >= fb and fc >= fb):
            return qb, fb, evals, False
        if not (math.isfinite(fa) and math.isfinite(fc)):
            # bounded by the q7 limit or by the end of this branch's feasible interval
            if xa < lo7 or xc > hi7:
                fl, ql = f(lo7 + 1e-4 if xa < lo7 else hi7 - 1e-4)
                evals += 1
                if fl < fb:
                    return ql, fl, evals, True
            return qb, fb, evals, True
        for _ in range(rounds):
            p, r = (xb - xa) * (fb - fc), (xb - xc) * (fb - fa)
            den = 2.0 * (p - r)
            if den == 0.0:
                break
            x = xb - ((xb - xa) * p - (xb - xc) * r) / den
            if not xa < x < xc or abs(x - xb) < self.q7_tol:
                break
            fx, qx = f(x)
            evals += 1
            if fx < fb:
                if x < xb:
                    xc, fc, xb, fb, qb = xb, fb, x, fx, qx
                else:
                    xa, fa, xb, fb, qb = xb, fb, x, fx, qx
            elif x < xb:
                xa, fa = x, fx
            else:
                xc, fc = x, fx
        return qb, fb, evals, True

    def _start_q7(self, seed: F64, T_tcp: F64) -> float:
        """A q7 guess for a target far from the seed: turn the seed's wrist so that its TCP,
        rotated about its own z, matches the target's, after the base has turned toward the
        target's azimuth (which also turns the tool about z by -dazimuth * (z_tool . z_base))."""
        m = self.model
        T_s = fk_tcp(seed, m)
        M = T_s[:3, :3].T @ T_tcp[:3, :3]
        turn = math.atan2(float(M[1, 0] - M[0, 1]), float(M[0, 0] + M[1, 1]))
        daz = math.atan2(float(T_tcp[1, 3]), float(T_tcp[0, 3])) - math.atan2(float(T_s[1, 3]), float(T_s[0, 3]))
        daz = (daz + math.pi) % (2 * math.pi) - math.pi
        q7 = float(seed[6]) + turn - daz * float(T_tcp[2, 2])
        # of the equivalent angles q7 + 2 k pi, take the one (clamped into the limits) nearest
        # the seed's q7: near the +-2.9 rad limits both ends of the range are candidates
        lo7, hi7 = m.q_lower[6] + 1e-3, m.q_upper[6] - 1e-3
        q7 = (q7 + math.pi) % (2 * math.pi) - math.pi
        best, best_key = q7, (2, math.inf)
        for k in (-1, 0, 1):
            x = q7 + k * 2 * math.pi
            xc = min(max(x, lo7), hi7)
            key = (0 if xc == x else 1, abs(xc - float(seed[6])))  # in range first, then nearest
            if key < best_key:
                best, best_key = xc, key
        return best

    def _local(self, F: _Frame, seed: list[float], seed_a: F64, T_tcp: F64) -> tuple[list[float] | None, int]:
        """Seed-local closed-form search: (solution or None, evaluations). Starts at the seed's
        q7, or at :meth:`_start_q7` when no branch there is inside the limits."""
        q7_start = seed[6]
        cands = _closed_form_q7(F, q7_start, seed[0], self.model)
        costs = [self._cost1(q, seed) for q in cands]
        fb = min(costs)
        evals = 1
        if not math.isfinite(fb):
            q7_start = self._start_q7(seed_a, T_tcp)
            cands = _closed_form_q7(F, q7_start, seed[0], self.model)
            costs = [self._cost1(q, seed) for q in cands]
            fb = min(costs)
            evals += 1
            if not math.isfinite(fb):
                return None, evals
        b = costs.index(fb)
        qb, fb, n, bracketed = self._line_search(F, seed, b, q7_start, fb, cands[b], 0.15, 4)
        evals += n
        if not bracketed or qb is None or fb > self.local_max_cost or \
                max(abs(x - s) for x, s in zip(qb[:6], seed[:6])) > self.local_max_rad:
            return None, evals  # no interior minimum, or far from the seed: sweep globally
        return qb, evals

    # -- global sweep ------------------------------------------------------------------------------
    def _sweep(self, T_flange: F64, q7s: F64, seed: F64) -> tuple[F64, F64, bool]:
        """(candidates (G, 8, 7), costs (G, 8), any real solution) over ``q7s``."""
        Q = analytic_ik(T_flange, q7s, float(seed[0]), self.model)
        cost = self._costs(Q.reshape(-1, DOF), seed).reshape(Q.shape[0], 8)
        return Q, cost, bool(np.isfinite(Q[:, :, 3]).any())

    def _global(self, T_flange: F64, F: _Frame, seed: F64) -> tuple[F64 | None, bool, int]:
        """Best swept solution (or None), whether a real solution exists, evaluations."""
        q7s = np.append(self._grid, seed[6])
        Q, cost, real = self._sweep(T_flange, q7s, seed)
        evals = q7s.size
        g, b = divmod(int(cost.argmin()), 8)
        if not math.isfinite(float(cost[g, b])):
            q7s = self._dense
            Q, cost, r2 = self._sweep(T_flange, q7s, seed)
            evals += q7s.size
            real = real or r2
            g, b = divmod(int(cost.argmin()), 8)
            if not math.isfinite(float(cost[g, b])):
                if not real:  # is the pose reachable with q7 outside its limits?
                    Qw = analytic_ik(T_flange, np.linspace(-math.pi, math.pi, 721), float(seed[0]), self.model)
                    evals += 721
                    real = bool(np.isfinite(Qw[:, :, 3]).any())
                return None, real, evals
        h = float(q7s[1] - q7s[0]) / 2
        q, _, n, _ = self._line_search(F, seed.tolist(), b, float(q7s[g]), float(cost[g, b]), Q[g, b].tolist(),
                                       h, self.refine_rounds)
        return (np.array(q) if q is not None else Q[g, b].copy()), real, evals + n

    def solve_fixed_q7(self, T_base_tcp_target: ArrayLike, q7: float, q_seed: ArrayLike) -> IKResult:
        """Closed-form solution with q7 held at ``q7`` (rad) on the branch closest to ``q_seed``
        (7,): exact and continuous along a Cartesian path. Falls back to :meth:`solve` when no
        solution at this q7 is inside the limits. Never raises."""
        t0 = time.perf_counter()
        try:
            seed = np.asarray(q_seed, dtype=np.float64).reshape(-1)
            T = np.asarray(T_base_tcp_target, dtype=np.float64)
            if not (self.analytic and check_pose(T, self.ortho_tol).ok and seed.shape == (DOF,)
                    and bool(np.isfinite(seed).all()) and math.isfinite(q7)):
                return self.solve(T, q_seed)
            m = self.model
            F = _frame(T @ m.T_tcp_flange, m)
            sl = seed.tolist()
            best, best_d = None, math.inf
            for q in _closed_form_q7(F, float(q7), sl[0], m):
                if q is None or not all(lo <= x <= hi for x, lo, hi in zip(q, m.q_lower, m.q_upper)):
                    continue
                dd = sum((x - s) * (x - s) for x, s in zip(q, sl))
                if dd < best_d:
                    best, best_d = q, dd
            if best is None:
                return self.solve(T, q_seed)
            qa = np.array(best)
            perr, rerr = pose_error(fk_tcp(qa, m), T)
            if perr > self.pos_tol_m or rerr > self.rot_tol_rad:
                return self.solve(T, q_seed)
            return IKResult(True, IKCode.OK, qa, perr, rerr, 1, time.perf_counter() - t0, "")
        except Exception as exc:  # noqa: BLE001 - never raise
            return IKResult(False, IKCode.INTERNAL_ERROR, _nan_q(), math.nan, math.nan, 0,
                            time.perf_counter() - t0, f"internal error: {type(exc).__name__}: {exc}")

    # -- DLS fallback -----------------------------------------------------------------------------
    def _dls(self, T_tcp: F64, q0: F64, deadline: float) -> tuple[F64, float, int]:
        """Levenberg-Marquardt on the twist error, clamped to the limits: (q, |e|^2, iterations)."""
        m = self.model
        q = q0.copy()
        T_cur, J = fk_and_jacobian(q, m)
        e = _twist_error(T_cur, T_tcp)
        err = float(e @ e)
        lam = 1e-2
        eye6 = np.eye(6)
        for it in range(self.dls_iters):
            if err < 1e-16 or time.perf_counter() > deadline:
                return q, err, it
            dq = J.T @ np.linalg.solve(J @ J.T + lam * lam * eye6, e)
            q_new = np.minimum(np.maximum(q + dq, m.lower), m.upper)
            T_new, J_new = fk_and_jacobian(q_new, m)
            e_new = _twist_error(T_new, T_tcp)
            err_new = float(e_new @ e_new)
            if err_new < err:
                q, J, e, err, lam = q_new, J_new, e_new, err_new, max(lam * 0.3, 1e-6)
            else:
                lam = min(lam * 4.0, 1.0)
        return q, err, self.dls_iters

    def _verified(self, q: F64, T_tcp: F64, iters: int, msg: str = "") -> _Attempt | None:
        perr, rerr = pose_error(fk_tcp(q, self.model), T_tcp)
        if perr <= self.pos_tol_m and rerr <= self.rot_tol_rad:
            return _Attempt(IKCode.OK, q, iters, msg, (perr, rerr))
        return None

    def _polish(self, F: _Frame, q: list[float], seed: list[float]) -> tuple[list[float], int]:
        """Newton steps along the self-motion near the shoulder singularity (upper arm almost
        vertical), where q1 - q3 swings fast with q7 and a line search in q7 cannot resolve the
        optimum: tangent n = dq/dq7 from the Jacobian, step dq7 = -(g.n) / (n^T H n), then the
        exact closed-form solution at the new q7 nearest the predicted q. Only when q1 and q3
        moved against each other from the seed (the singular trade-off)."""
        m = self.model
        if not (abs(math.sin(q[1])) < self.polish_sin_q2
                and (q[0] - seed[0]) * (q[2] - seed[2]) < -self.polish_trigger):
            return q, 0
        f = self._cost1(q, seed)
        n_evals = 0
        quad = self._quad.tolist()
        for _ in range(self.polish_steps):
            J = jacobian(np.array(q), m)
            try:
                a = np.linalg.solve(J[:, :6], -J[:, 6])
            except np.linalg.LinAlgError:
                break
            n = a.tolist() + [1.0]
            g = [2.0 * (x - s) + 2.0 * (wc * (x - c)) for x, s, (_, _, c, wc, _, _) in zip(q, seed, self._joint_consts)]
            curv = 2.0 * sum(h * nj * nj for h, nj in zip(quad, n))
            step = -sum(gj * nj for gj, nj in zip(g, n)) / curv
            step = max(-0.2, min(0.2, step))
            improved = False
            for _ in range(3):
                x = min(max(q[6] + step, m.q_lower[6]), m.q_upper[6])
                pred = [qj + step * nj for qj, nj in zip(q, n)]
                best, best_d = None, math.inf
                for cand in _closed_form_q7(F, x, pred[0], m):
                    if cand is not None:
                        d = sum((u - v) * (u - v) for u, v in zip(cand, pred))
                        if d < best_d:
                            best, best_d = cand, d
                n_evals += 1
                fc = self._cost1(best, seed)
                if best is not None and fc < f:
                    q, f, improved = best, fc, True
                    break
                step *= 0.5
            if not improved or abs(step) < 1e-7:
                break
        return q, n_evals

    def _solve(self, T_tcp: F64, T_flange: F64, seed: F64, deadline: float) -> _Attempt:
        m = self.model
        real, iters = True, 0
        if self.analytic:
            F = _frame(T_flange, m)
            sl = seed.tolist()
            if self.local:
                ql, iters = self._local(F, sl, seed, T_tcp)
                if ql is not None:
                    ql, n = self._polish(F, ql, sl)
                    iters += n
                    if (att := self._verified(np.array(ql), T_tcp, iters)) is not None:
                        return att
            q, real, n = self._global(T_flange, F, seed)
            iters += n
            if q is not None:
                qp, n = self._polish(F, q.tolist(), sl)
                iters += n
                if (att := self._verified(np.array(qp), T_tcp, iters)) is not None:
                    return att
            if not real:
                return _Attempt(IKCode.UNREACHABLE, seed, iters, "outside the workspace: no solution "
                                "at any q7 in [-pi, pi], even ignoring the joint limits")
        best_q, best_err = seed, math.inf
        rng = np.random.default_rng(self.rng_seed)
        starts: Sequence[F64] = [seed] + [rng.uniform(m.lower, m.upper) for _ in range(self.restarts)]
        for q0 in starts:
            if time.perf_counter() > deadline:
                break
            q, err, n = self._dls(T_tcp, q0, deadline)
            iters += n
            if (att := self._verified(q, T_tcp, iters, "solved by the DLS fallback")) is not None:
                return att
            if err < best_err:
                best_q, best_err = q, err
        if not self.analytic and time.perf_counter() > deadline:
            return _Attempt(IKCode.TIMEOUT, best_q, iters, "time budget exhausted")
        return _Attempt(IKCode.JOINT_LIMITS, best_q, iters,
                        "solutions exist only outside the joint limits")


#: Solver registry: name -> class (construct with a PandaModel and keyword options).
SOLVERS: dict[str, type[IKSolver]] = {"baseline": BaselineIK, "production": ProductionIK}


def make_solver(name: str, model: PandaModel = DEFAULT_MODEL, **options: float | int | bool) -> IKSolver:
    """Instantiate a solver by registry name; raises ConfigError naming the valid names."""
    cls = SOLVERS.get(name)
    if cls is None:
        raise ConfigError(f"unknown IK solver {name!r}; valid solvers: {', '.join(sorted(SOLVERS))}")
    return cls(model, **options)
