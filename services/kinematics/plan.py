"""Time-parameterised joint trajectories (ruckig), straight Cartesian TCP lines, safety checks.

* :func:`plan_joint` - start (optionally moving) -> optional joint waypoints -> goal, within the
  velocity / acceleration / jerk limits (scaled), sampled every ``dt``. The installed ruckig
  computes intermediate waypoints only through its cloud API, so segments are chained offline:
  each waypoint is passed at rest, or (``blend=True``) with a heuristic pass-through velocity,
  falling back to rest when that segment would leave the joint limits.
* :func:`plan_cartesian_line` - descend / lift: TCP position interpolated linearly and rotation
  by slerp; the path parameter s(t) is a jerk-limited ruckig profile whose limits come from the
  path's joint derivatives; every sample is an exact closed-form IK solution (q7 held, seeded by
  the previous sample); joint velocity / acceleration by finite differences, then verified.
* :func:`check_trajectory` - FK of every link origin (plus points along the links), the flange,
  the TCP and points on the hand: none below the floor, none inside axis-aligned boxes or
  vertical cylinders, except tool points (TCP, finger tips) inside explicit allowed zones.

Everything is in the robot base frame (``panda_link0``), SI units. Functions return NamedTuples
with a :class:`PlanCode` / :class:`SafetyCode`; bad input never raises.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any, NamedTuple, Sequence, Union

import numpy as np
import ruckig
from numpy.typing import ArrayLike, NDArray

from .fk import DEFAULT_MODEL, FLANGE, TCP, fk_frames, fk_tcp
from .ik import IKSolver, ProductionIK
from .panda import DOF, PandaModel
from .poses import check_pose, make_pose

__all__ = [
    "PlanCode",
    "JointTrajectory",
    "PlanResult",
    "Box",
    "Cylinder",
    "SafetySpec",
    "SafetyCode",
    "SafetyResult",
    "plan_joint",
    "plan_to_pose",
    "plan_cartesian_line",
    "check_trajectory",
    "check_limits",
    "safety_from_world",
    "HAND_POINTS",
    "TOOL_POINTS",
]

F64 = NDArray[np.float64]
DEFAULT_DT = 0.01


class PlanCode(IntEnum):
    """Outcome of a planning request."""

    OK = 0
    MALFORMED_INPUT = 1  # wrong sizes, non-numeric, bad dt / scales
    NOT_FINITE = 2  # NaN or inf in the request
    NON_ORTHONORMAL = 3  # a pose rotation is not a rotation
    JOINT_LIMITS = 4  # start, waypoint or goal outside the joint limits
    IK_FAILED = 5  # a Cartesian sample has no IK solution (reach, limits, branch switch)
    UNSAFE = 6  # the trajectory violates the floor or an obstacle
    PLANNER_ERROR = 7  # ruckig failed or a sampled limit check failed
    INTERNAL_ERROR = 8


class JointTrajectory(NamedTuple):
    """Samples every ``dt``: t (N,) s from 0; q, qd, qdd (N, 7) rad, rad/s, rad/s^2.
    The first sample is the start state, the last the goal (at rest unless stated)."""

    t: F64
    q: F64
    qd: F64
    qdd: F64

    @property
    def duration_s(self) -> float:
        return float(self.t[-1]) if self.t.size else 0.0


class PlanResult(NamedTuple):
    ok: bool
    code: PlanCode
    trajectory: JointTrajectory | None
    duration_s: float
    message: str


class Box(NamedTuple):
    """Axis-aligned box, base frame: corners ``lo`` and ``hi`` (3,) m."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]


class Cylinder(NamedTuple):
    """Vertical cylinder, base frame: axis at ``center_xy`` m, ``radius`` m, z in [z_lo, z_hi]."""

    center_xy: tuple[float, float]
    radius: float
    z_lo: float
    z_hi: float


Shape = Union[Box, Cylinder]


class SafetySpec(NamedTuple):
    """What :func:`check_trajectory` checks against (base frame, m)."""

    floor_z: float = 0.0
    obstacles: tuple[Shape, ...] = ()
    allowed_zones: tuple[Shape, ...] = ()  # tool points inside these are exempt from obstacles
    margin_m: float = 0.0


class SafetyCode(IntEnum):
    OK = 0
    MALFORMED_INPUT = 1
    BELOW_FLOOR = 2
    IN_OBSTACLE = 3


class SafetyResult(NamedTuple):
    """``sample_index`` / ``point`` / ``obstacle_index`` of the first violation (-1 / "" / -1
    when ok); ``min_clearance_m``: smallest signed distance of any checked point to any
    obstacle or the floor (negative = penetration; inf if nothing to check)."""

    ok: bool
    code: SafetyCode
    sample_index: int
    point: str
    obstacle_index: int
    min_clearance_m: float
    message: str


#: Points on the hand in the hand frame (the flange rotated by the TCP yaw), m: the housing's
#: outer corners and the finger tips at full opening. Finger tips and the TCP are "tool points".
HAND_POINTS: dict[str, tuple[float, float, float]] = {
    "hand_left": (0.0, 0.105, 0.06),
    "hand_right": (0.0, -0.105, 0.06),
    "hand_front": (0.03, 0.0, 0.06),
    "hand_back": (-0.03, 0.0, 0.06),
    "finger_left": (0.0, 0.04, 0.1034),
    "finger_right": (0.0, -0.04, 0.1034),
}
TOOL_POINTS: frozenset[str] = frozenset({"tcp", "finger_left", "finger_right"})


def _fail(code: PlanCode, msg: str) -> PlanResult:
    return PlanResult(False, code, None, 0.0, msg)


def _joints(x: object, what: str, model: PandaModel, check_limits: bool = True) -> F64 | PlanResult:
    """Seven finite joint values (rad) from ``x``, or the PlanResult refusing them."""
    try:
        q = np.array(x, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        return _fail(PlanCode.MALFORMED_INPUT, f"{what} is not numeric")
    if q.shape != (DOF,):
        return _fail(PlanCode.MALFORMED_INPUT, f"{what}: {q.size} values, expected 7")
    if not np.isfinite(q).all():
        return _fail(PlanCode.NOT_FINITE, f"{what} is not finite")
    if check_limits and not model.within_limits(q, 1e-9):
        bad = [i + 1 for i in range(DOF) if not model.q_lower[i] - 1e-9 <= q[i] <= model.q_upper[i] + 1e-9]
        return _fail(PlanCode.JOINT_LIMITS, f"{what} outside the joint limits (joints {bad})")
    return q


def _pose_refusal(T: object, what: str) -> PlanResult | None:
    chk = check_pose(T)
    if chk.ok:
        return None
    code = {1: PlanCode.MALFORMED_INPUT, 2: PlanCode.NOT_FINITE}.get(int(chk.issue), PlanCode.NON_ORTHONORMAL)
    return _fail(code, f"{what}: {chk.message}")


def _scales(dt: float, scales: Sequence[float]) -> str:
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and 1e-4 <= dt <= 1.0):
        return f"dt must be in [1e-4, 1] s, got {dt!r}"
    for s in scales:
        if not (isinstance(s, (int, float)) and math.isfinite(s) and 0.0 < s <= 1.0):
            return f"velocity/acceleration/jerk scales must be in (0, 1], got {s!r}"
    return ""


def check_limits(traj: JointTrajectory, model: PandaModel = DEFAULT_MODEL, *, velocity_scale: float = 1.0,
                 acceleration_scale: float = 1.0, rel_tol: float = 1e-6) -> str:
    """Empty string if every sample is inside the position, (scaled) velocity and acceleration
    limits (with a relative tolerance), else a description of the first violation."""
    q, qd, qdd = traj.q, traj.qd, traj.qdd
    tol_q = 1e-9
    if np.any(q < model.lower - tol_q) or np.any(q > model.upper + tol_q):
        i = int(np.argmax(np.any((q < model.lower - tol_q) | (q > model.upper + tol_q), axis=1)))
        return f"sample {i} outside the joint limits"
    for name, val, lim in (("velocity", qd, model.vmax * velocity_scale),
                           ("acceleration", qdd, model.amax * acceleration_scale)):
        over = np.abs(val) > lim * (1 + rel_tol) + 1e-12
        if over.any():
            i, j = np.argwhere(over)[0]
            return f"sample {i} joint {j + 1} {name} {val[i, j]:.4g} exceeds {lim[j]:.4g}"
    return ""


# ------------------------------------------------------------------------------- joint space
def _segment(q0: F64, v0: F64, a0: F64, q1: F64, v1: F64, limits: tuple[F64, F64, F64],
             model: PandaModel) -> ruckig.Trajectory | None:
    inp = ruckig.InputParameter(DOF)
    inp.current_position, inp.current_velocity, inp.current_acceleration = q0.tolist(), v0.tolist(), a0.tolist()
    inp.target_position, inp.target_velocity = q1.tolist(), v1.tolist()
    inp.target_acceleration = [0.0] * DOF
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (x.tolist() for x in limits)
    inp.max_position, inp.min_position = model.q_upper, model.q_lower
    traj = ruckig.Trajectory(DOF)
    try:
        res = ruckig.Ruckig(DOF).calculate(inp, traj)
    except RuntimeError:
        return None
    return traj if res in (ruckig.Result.Working, ruckig.Result.Finished) else None


def _via_velocity(prev: F64, wp: F64, nxt: F64, vlim: F64, fraction: float) -> F64:
    """Heuristic pass-through velocity at a waypoint: where a joint keeps its direction, the
    smaller of the two average speeds of the adjacent segments at full speed, times ``fraction``."""
    d_in, d_out = wp - prev, nxt - wp
    t_in = max(float(np.max(np.abs(d_in) / vlim)), 1e-9)
    t_out = max(float(np.max(np.abs(d_out) / vlim)), 1e-9)
    same = np.sign(d_in) * np.sign(d_out) > 0
    v = np.sign(d_in) * np.minimum(np.abs(d_in) / t_in, np.abs(d_out) / t_out) * fraction
    return np.where(same, np.clip(v, -vlim, vlim), 0.0)


def _sample(segments: list[ruckig.Trajectory], dt: float) -> JointTrajectory:
    total = sum(s.duration for s in segments)
    n = int(math.floor(total / dt + 1e-9)) + 1
    ts: F64 = np.arange(n, dtype=np.float64) * dt
    if total - ts[-1] > 1e-9:
        ts = np.append(ts, total)
    q = np.empty((ts.size, DOF))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    k, t0 = 0, 0.0
    for i, t in enumerate(ts.tolist()):
        while k < len(segments) - 1 and t > t0 + segments[k].duration + 1e-12:
            t0 += segments[k].duration
            k += 1
        p, v, a = segments[k].at_time(min(max(t - t0, 0.0), segments[k].duration))
        q[i], qd[i], qdd[i] = p, v, a
    return JointTrajectory(ts, q, qd, qdd)


def plan_joint(start: ArrayLike, goal: ArrayLike, waypoints: Sequence[ArrayLike] = (), *,
               dt: float = DEFAULT_DT, velocity_scale: float = 1.0, acceleration_scale: float = 1.0,
               jerk_scale: float = 1.0, start_velocity: ArrayLike | None = None,
               start_acceleration: ArrayLike | None = None, blend: bool = False,
               blend_fraction: float = 0.5, safety: SafetySpec | None = None,
               model: PandaModel = DEFAULT_MODEL) -> PlanResult:
    """Time-optimal (per segment) jerk-limited trajectory start -> waypoints -> goal (rad).

    ``start_velocity`` / ``start_acceleration`` (7,): current motion (default rest). The goal is
    reached at rest. Limits = model limits x scales. With ``safety`` the sampled trajectory is
    also checked by :func:`check_trajectory` (code UNSAFE). Never raises.
    """
    try:
        err = _scales(dt, (velocity_scale, acceleration_scale, jerk_scale))
        if err:
            return _fail(PlanCode.MALFORMED_INPUT, err)
        q0 = _joints(start, "start", model)
        if isinstance(q0, PlanResult):
            return q0
        pts: list[F64] = []
        for i, w in enumerate(list(waypoints) + [goal]):
            qw = _joints(w, "goal" if i == len(waypoints) else f"waypoint {i}", model)
            if isinstance(qw, PlanResult):
                return qw
            pts.append(qw)
        v0 = np.zeros(DOF) if start_velocity is None else _joints(start_velocity, "start_velocity", model, False)
        a0 = np.zeros(DOF) if start_acceleration is None else _joints(start_acceleration, "start_acceleration", model, False)
        if isinstance(v0, PlanResult):
            return v0
        if isinstance(a0, PlanResult):
            return a0
        limits = (model.vmax * velocity_scale, model.amax * acceleration_scale, model.jmax * jerk_scale)
        if np.any(np.abs(v0) > limits[0] + 1e-9):
            return _fail(PlanCode.JOINT_LIMITS, "start velocity exceeds the velocity limits")
        segments: list[ruckig.Trajectory] = []
        cur_q, cur_v, cur_a = q0, v0, a0
        for i, target in enumerate(pts):
            v_target = np.zeros(DOF)
            if blend and i < len(pts) - 1:
                v_target = _via_velocity(cur_q, target, pts[i + 1], limits[0], blend_fraction)
            seg = _segment(cur_q, cur_v, cur_a, target, v_target, limits, model)
            if seg is None and np.any(v_target):
                v_target = np.zeros(DOF)
                seg = _segment(cur_q, cur_v, cur_a, target, v_target, limits, model)
            if seg is None:
                return _fail(PlanCode.PLANNER_ERROR, f"ruckig found no trajectory for segment {i}")
            segments.append(seg)
            cur_q, cur_v, cur_a = target, v_target, np.zeros(DOF)
        traj = _sample(segments, dt)
        traj.q[-1], traj.qd[-1], traj.qdd[-1] = pts[-1], 0.0, 0.0
        return _finish(traj, model, velocity_scale, acceleration_scale, safety)
    except Exception as exc:  # noqa: BLE001 - never raise
        return _fail(PlanCode.INTERNAL_ERROR, f"internal error: {type(exc).__name__}: {exc}")


def _finish(traj: JointTrajectory, model: PandaModel, vs: float, acc_s: float,
            safety: SafetySpec | None) -> PlanResult:
    err = check_limits(traj, model, velocity_scale=vs, acceleration_scale=acc_s)
    if err:
        return _fail(PlanCode.PLANNER_ERROR, f"sampled trajectory fails its limit check: {err}")
    if safety is not None:
        chk = check_trajectory(traj.q, safety, model=model)
        if not chk.ok:
            return PlanResult(False, PlanCode.UNSAFE, traj, traj.duration_s, chk.message)
    return PlanResult(True, PlanCode.OK, traj, traj.duration_s, "")


def plan_to_pose(start: ArrayLike, T_base_tcp_goal: ArrayLike, *, solver: IKSolver | None = None,
                 **kwargs: Any) -> PlanResult:
    """IK for the goal pose (seeded by ``start``), then :func:`plan_joint` (same keywords)."""
    try:
        model: PandaModel = kwargs.get("model", DEFAULT_MODEL)
        q0 = _joints(start, "start", model)
        if isinstance(q0, PlanResult):
            return q0
        bad = _pose_refusal(T_base_tcp_goal, "goal")
        if bad is not None:
            return bad
        ik = solver or ProductionIK(model)
        res = ik.solve(T_base_tcp_goal, q0)
        if not res.ok:
            return _fail(PlanCode.IK_FAILED, f"goal IK: {res.code.name}: {res.message}")
        return plan_joint(q0, res.q, **kwargs)
    except Exception as exc:  # noqa: BLE001
        return _fail(PlanCode.INTERNAL_ERROR, f"internal error: {type(exc).__name__}: {exc}")


# ------------------------------------------------------------------------------- Cartesian line
def _rotvec(R: F64) -> F64:
    """Rotation vector (axis * angle, rad) of a rotation matrix (3, 3), robust near pi."""
    c = max(-1.0, min(1.0, (float(np.trace(R)) - 1.0) / 2.0))
    angle = math.acos(c)
    if angle < 1e-9:
        return np.zeros(3)
    if angle > math.pi - 1e-6:
        M = (R + np.eye(3)) / 2.0
        axis = M[:, int(np.argmax(np.diag(M)))]
        return axis / np.linalg.norm(axis) * angle
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return w / (2.0 * math.sin(angle)) * angle


def _axis_angle_matrix(rv: F64) -> F64:
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return np.eye(3)
    k = rv / angle
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * (K @ K)


class _Line(NamedTuple):
    p0: F64
    dp: F64
    R0: F64
    rv: F64  # rotation vector of R0^T R1, in the R0 frame

    def pose(self, s: float) -> F64:
        return make_pose(self.R0 @ _axis_angle_matrix(self.rv * s), self.p0 + self.dp * s)


def _line_ik(line: _Line, ss: Sequence[float], q_start: F64, ik: IKSolver, max_jump: float
             ) -> tuple[F64 | None, str]:
    """Exact IK at each path parameter in ``ss`` (q7 held at the start's value when possible),
    each seeded by the previous; refuses a jump larger than ``max_jump`` rad between samples."""
    out = np.empty((len(ss), DOF))
    prev = q_start
    q7 = float(q_start[6])
    fixed = getattr(ik, "solve_fixed_q7", None)
    for i, s in enumerate(ss):
        T = line.pose(s)
        r = fixed(T, q7, prev) if fixed is not None else ik.solve(T, prev)
        if not r.ok:
            return None, f"IK failed at s={s:.3f}: {r.code.name}: {r.message}"
        if i > 0 and float(np.max(np.abs(r.q - prev))) > max_jump:
            return None, f"IK branch switch at s={s:.3f} (joint jump {float(np.max(np.abs(r.q - prev))):.3f} rad)"
        out[i] = r.q
        prev = r.q
    return out, ""


def plan_cartesian_line(q_start: ArrayLike, T_base_tcp_goal: ArrayLike, *, dt: float = DEFAULT_DT,
                        velocity_scale: float = 1.0, acceleration_scale: float = 1.0,
                        jerk_scale: float = 1.0, max_tcp_speed_m_s: float | None = None,
                        solver: IKSolver | None = None, geometric_step_m: float = 0.005,
                        safety: SafetySpec | None = None, model: PandaModel = DEFAULT_MODEL) -> PlanResult:
    """Straight TCP line from FK(q_start) to ``T_base_tcp_goal`` (4, 4): linear in position,
    slerp in rotation, starting and ending at rest, every sample an IK solution on the line.

    The path parameter follows a jerk-limited ruckig profile whose limits are derived from the
    path's joint derivatives (estimated on a ``geometric_step_m`` pre-pass) so that the joint
    velocity / acceleration limits x scales hold; the sampled trajectory is verified and the
    profile slowed down (up to 6 times) if a finite-difference check fails. Never raises.
    """
    try:
        err = _scales(dt, (velocity_scale, acceleration_scale, jerk_scale))
        if err:
            return _fail(PlanCode.MALFORMED_INPUT, err)
        if max_tcp_speed_m_s is not None and not (math.isfinite(max_tcp_speed_m_s) and max_tcp_speed_m_s > 0):
            return _fail(PlanCode.MALFORMED_INPUT, "max_tcp_speed_m_s must be > 0")
        q0 = _joints(q_start, "start", model)
        if isinstance(q0, PlanResult):
            return q0
        bad = _pose_refusal(T_base_tcp_goal, "goal")
        if bad is not None:
            return bad
        T1 = np.asarray(T_base_tcp_goal, dtype=np.float64)
        T0 = fk_tcp(q0, model)
        line = _Line(T0[:3, 3], T1[:3, 3] - T0[:3, 3], T0[:3, :3], _rotvec(T0[:3, :3].T @ T1[:3, :3]))
        length = float(np.linalg.norm(line.dp)) + 0.1 * float(np.linalg.norm(line.rv))  # m (+ 0.1 m / rad)
        if length < 1e-9:
            traj = JointTrajectory(np.zeros(1), q0[None].copy(), np.zeros((1, DOF)), np.zeros((1, DOF)))
            return _finish(traj, model, velocity_scale, acceleration_scale, safety)
        ik = solver or ProductionIK(model)
        n_geo = max(8, int(math.ceil(length / geometric_step_m)) + 1)
        s_geo = np.linspace(0.0, 1.0, n_geo)
        Q, msg = _line_ik(line, s_geo.tolist(), q0, ik, max_jump=0.35)
        if Q is None:
            return _fail(PlanCode.IK_FAILED, msg)
        ds = 1.0 / (n_geo - 1)
        d1 = np.abs(np.gradient(Q, ds, axis=0)).max(axis=0)  # max |dq/ds| per joint
        d2 = np.abs(np.diff(Q, 2, axis=0)).max(axis=0) / ds**2 if n_geo > 2 else np.zeros(DOF)
        vlim, alim, jlim = model.vmax * velocity_scale, model.amax * acceleration_scale, model.jmax * jerk_scale
        with np.errstate(divide="ignore"):
            sd_max = float(np.min(np.where(d1 > 0, vlim / d1, np.inf)))
            if max_tcp_speed_m_s is not None and float(np.linalg.norm(line.dp)) > 0:
                sd_max = min(sd_max, max_tcp_speed_m_s / float(np.linalg.norm(line.dp)))
        safety_factor = 0.9
        last_err = ""
        for _ in range(6):
            sd = sd_max * safety_factor
            with np.errstate(divide="ignore", invalid="ignore"):
                room = alim - d2 * sd * sd  # acceleration left for sddot after the centripetal term
                if np.any(room <= 0):
                    sd = float(np.min(np.sqrt(0.5 * alim / np.maximum(d2, 1e-12))))
                    room = alim - d2 * sd * sd
                sdd = float(np.min(np.where(d1 > 0, room / d1, np.inf)))
                sddd = float(np.min(np.where(d1 > 0, 0.5 * jlim / d1, np.inf)))
            sdd = sdd if math.isfinite(sdd) else 1e3
            sddd = sddd if math.isfinite(sddd) else 1e5
            timed, last_err = _line_profile(line, q0, ik, min(sd, 1e3), sdd, sddd, dt)
            if timed is None:
                return _fail(PlanCode.IK_FAILED, last_err)
            traj = timed
            last_err = check_limits(traj, model, velocity_scale=velocity_scale, acceleration_scale=acceleration_scale)
            if not last_err:
                return _finish(traj, model, velocity_scale, acceleration_scale, safety)
            safety_factor *= 0.7
        return _fail(PlanCode.PLANNER_ERROR, f"could not time the line within the limits: {last_err}")
    except Exception as exc:  # noqa: BLE001 - never raise
        return _fail(PlanCode.INTERNAL_ERROR, f"internal error: {type(exc).__name__}: {exc}")


def _line_profile(line: _Line, q0: F64, ik: IKSolver, sd: float, sdd: float, sddd: float,
                  dt: float) -> tuple[JointTrajectory | None, str]:
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [1.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [sd], [sdd], [sddd]
    prof = ruckig.Trajectory(1)
    res = ruckig.Ruckig(1).calculate(inp, prof)
    if res not in (ruckig.Result.Working, ruckig.Result.Finished):
        return None, f"ruckig failed on the path profile: {res}"
    total = prof.duration
    ts: F64 = np.arange(int(math.floor(total / dt + 1e-9)) + 1, dtype=np.float64) * dt
    if total - ts[-1] > 1e-9:
        ts = np.append(ts, total)
    ss = [min(1.0, max(0.0, prof.at_time(float(t))[0][0])) for t in ts]
    ss[-1] = 1.0
    Q, msg = _line_ik(line, ss, q0, ik, max_jump=0.35)
    if Q is None:
        return None, msg
    Q[0] = q0
    if ts.size < 3:
        z = np.zeros_like(Q)
        return JointTrajectory(ts, Q, z, z.copy()), ""
    qd = np.gradient(Q, ts, axis=0)
    qdd = np.gradient(qd, ts, axis=0)
    qd[0] = qd[-1] = 0.0
    qdd[0] = qdd[-1] = 0.0
    return JointTrajectory(ts, Q, qd, qdd), ""


# ------------------------------------------------------------------------------- safety
def _points(q: F64, model: PandaModel, segment_points: int) -> tuple[F64, list[str]]:
    """Check points (N, P, 3) and their names for configurations q (N, 7)."""
    frames = fk_frames(q, model)  # (N, 9, 4, 4)
    origins = frames[:, :FLANGE + 1, :3, 3]  # link1..link7, flange
    names = [f"link{i}" for i in range(1, 8)] + ["flange"]
    pts = [origins]
    for k in range(1, segment_points + 1):  # points along the skeleton between consecutive origins
        f = k / (segment_points + 1)
        pts.append(origins[:, :-1] * (1 - f) + origins[:, 1:] * f)
        names += [f"{names[i]}-{names[i + 1]}@{f:.2f}" for i in range(len(origins[0]) - 1)]
    R_hand = frames[:, TCP, :3, :3]  # the hand frame has the TCP orientation, at the flange
    hp = np.array(list(HAND_POINTS.values()))  # (H, 3)
    pts.append(frames[:, FLANGE, None, :3, 3] + np.einsum("nij,hj->nhi", R_hand, hp))
    names += list(HAND_POINTS)
    pts.append(frames[:, TCP, None, :3, 3])
    names.append("tcp")
    return np.concatenate(pts, axis=1), names


def _signed_distance(P: F64, shape: Shape) -> F64:
    """Signed distance (N, P) m of points P (N, P, 3) to a shape (negative inside)."""
    if isinstance(shape, Box):
        lo, hi = np.asarray(shape.lo, dtype=float), np.asarray(shape.hi, dtype=float)
        d = np.maximum(lo - P, P - hi)  # per axis, positive outside
        outside = np.linalg.norm(np.maximum(d, 0.0), axis=-1)
        return np.where(np.all(d <= 0, axis=-1), np.max(d, axis=-1), outside)
    cx, cy = shape.center_xy
    dr = np.hypot(P[..., 0] - cx, P[..., 1] - cy) - shape.radius
    dz = np.maximum(shape.z_lo - P[..., 2], P[..., 2] - shape.z_hi)
    outside = np.hypot(np.maximum(dr, 0.0), np.maximum(dz, 0.0))
    return np.where((dr <= 0) & (dz <= 0), np.maximum(dr, dz), outside)


def check_trajectory(samples: JointTrajectory | ArrayLike, safety: SafetySpec | None = None, *,
                     floor_z: float | None = None, obstacles: Sequence[Shape] | None = None,
                     allowed_zones: Sequence[Shape] | None = None, margin_m: float | None = None,
                     segment_points: int = 2, model: PandaModel = DEFAULT_MODEL) -> SafetyResult:
    """Check configurations (N, 7) rad (or a :class:`JointTrajectory`) against the floor,
    obstacles (boxes / cylinders, inflated by ``margin_m``) and allowed zones for the tool
    points. Keywords override the fields of ``safety``. Never raises."""
    try:
        spec = safety or SafetySpec()
        floor = spec.floor_z if floor_z is None else float(floor_z)
        obs = tuple(spec.obstacles if obstacles is None else obstacles)
        zones = tuple(spec.allowed_zones if allowed_zones is None else allowed_zones)
        margin = spec.margin_m if margin_m is None else float(margin_m)
        q = np.asarray(samples.q if isinstance(samples, JointTrajectory) else samples, dtype=np.float64)
        if q.ndim == 1:
            q = q[None]
        if q.ndim != 2 or q.shape[1] != DOF or q.shape[0] == 0:
            return SafetyResult(False, SafetyCode.MALFORMED_INPUT, -1, "", -1, math.nan,
                                f"samples must be (N, 7), got {q.shape}")
        if not np.isfinite(q).all() or not math.isfinite(floor) or not math.isfinite(margin):
            return SafetyResult(False, SafetyCode.MALFORMED_INPUT, -1, "", -1, math.nan, "samples not finite")
        P, names = _points(q, model, max(0, int(segment_points)))
        tool = np.array([n in TOOL_POINTS for n in names])
        clearance = P[..., 2] - floor
        below = clearance < margin
        min_clear = float(clearance.min())
        if below.any():
            i, j = np.argwhere(below)[0]
            return SafetyResult(False, SafetyCode.BELOW_FLOOR, int(i), names[j], -1, min_clear,
                                f"sample {i}: {names[j]} at z={P[i, j, 2]:.3f} m is below the floor "
                                f"{floor:.3f} m (+ margin {margin:.3f})")
        exempt = np.zeros(P.shape[:2], dtype=bool)
        for z in zones:
            exempt |= (_signed_distance(P, z) <= 0.0) & tool
        for k, shape in enumerate(obs):
            d = _signed_distance(P, shape)
            d = np.where(exempt, np.inf, d)
            min_clear = min(min_clear, float(d.min()))
            hit = d < margin
            if hit.any():
                i, j = np.argwhere(hit)[0]
                return SafetyResult(False, SafetyCode.IN_OBSTACLE, int(i), names[j], k, min_clear,
                                    f"sample {i}: {names[j]} at {np.round(P[i, j], 3).tolist()} is inside "
                                    f"obstacle {k} ({type(shape).__name__}, margin {margin:.3f} m)")
        return SafetyResult(True, SafetyCode.OK, -1, "", -1, min_clear, "")
    except Exception as exc:  # noqa: BLE001 - never raise
        return SafetyResult(False, SafetyCode.MALFORMED_INPUT, -1, "", -1, math.nan,
                            f"internal error: {type(exc).__name__}: {exc}")


def safety_from_world(world: Any, team: str, *, grasp_zones: bool = False, margin_m: float = 0.01,
                      grasp_zone_height_m: float = 0.03) -> SafetySpec:
    """The challenge obstacles in ``team``'s base frame from a
    :class:`pickbus.world.config.WorldConfig`: static and goal platforms (boxes from the table to
    their tops) and the turntable (a cylinder from the floor to its top); the floor is the table
    top. ``grasp_zones=True`` lets the TCP / finger tips go ``grasp_zone_height_m`` below each
    top (over the platforms and the turntable), i.e. the explicit "allowed zone" of a grasp."""
    t = world.teams[team]
    bx, by = float(t.base_pos[0]), float(t.base_pos[1])
    c, s = math.cos(-float(t.base_yaw)), math.sin(-float(t.base_yaw))

    def to_base(x: float, y: float) -> tuple[float, float]:
        dx, dy = x - bx, y - by
        return c * dx - s * dy, s * dx + c * dy

    floor = float(world.table.top_z)
    hx, hy = float(world.platform.size[0]) / 2, float(world.platform.size[1]) / 2
    top = float(world.platform.top_z)
    obstacles: list[Shape] = []
    zones: list[Shape] = []
    for xy in (t.static_platform_xy, t.goal_platform_xy):
        px, py = to_base(float(xy[0]), float(xy[1]))
        obstacles.append(Box((px - hx, py - hy, floor - 1.0), (px + hx, py + hy, top)))
        zones.append(Box((px - hx, py - hy, top - grasp_zone_height_m), (px + hx, py + hy, top + 1.0)))
    tt = world.turntable
    cx, cy = to_base(float(tt.centre_xy[0]), float(tt.centre_xy[1]))
    obstacles.append(Cylinder((cx, cy), float(tt.radius), floor - 1.0, float(tt.top_z)))
    zones.append(Cylinder((cx, cy), float(tt.radius), float(tt.top_z) - grasp_zone_height_m, float(tt.top_z) + 1.0))
    return SafetySpec(floor, tuple(obstacles), tuple(zones) if grasp_zones else (), margin_m)
