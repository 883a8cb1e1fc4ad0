"""Command validation: every refusal is a :class:`RefusalCode` with human text.

Checks are made against the :class:`~bridge.interface.RobotSpec` before anything moves;
a refused command changes nothing. Tolerances are relative (``slack``) to absorb rounding in
trajectories that were planned right at the limits.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np
import numpy.typing as npt

from bridge.guard import GuardSpec
from bridge.interface import RobotSpec, Vec
from pickbus.v1 import robot_pb2

__all__ = ["Verdict", "check_positions", "POSITION_TOLERANCE_RAD", "check_target", "check_trajectory", "check_guard", "check_stream", "check_gripper", "OK",
           "MAX_TRAJECTORY_POINTS", "MAX_COMMAND_BYTES", "GUARD_FORCE_UNAVAILABLE", "command_id_of"]

R = robot_pb2


class Verdict(NamedTuple):
    code: robot_pb2.RefusalCode.ValueType        # robot_pb2.RefusalCode value; REFUSAL_NONE = accepted
    message: str

    @property
    def ok(self) -> bool:
        return self.code == R.REFUSAL_NONE


OK = Verdict(R.REFUSAL_NONE, "accepted")
#: The most points a ``joint_trajectory`` may have (refused TOO_LARGE beyond): 10 s at 1 kHz, many
#: times what the planner sends (about 100 points a second). Checks run off the control loop, but
#: the bound keeps one command's checking and memory small.
MAX_TRAJECTORY_POINTS = 10_000
#: The largest command payload the bridge decodes (bytes; refused TOO_LARGE before parsing beyond):
#: a trajectory of MAX_TRAJECTORY_POINTS points with velocities is about 1.3 MB.
MAX_COMMAND_BYTES = 8_000_000
#: the accepted verdict's first word (and the bridge's counter) for a guard whose force check was dropped
GUARD_FORCE_UNAVAILABLE = "guard_force_unavailable"
#: how far outside a position limit a commanded position may be and still be accepted (rounding in
#: trajectories planned right at the limits), rad
POSITION_TOLERANCE_RAD = 1e-6
_POS_EPS = POSITION_TOLERANCE_RAD


def command_id_of(data: bytes, scan_fields: int = 8) -> int:
    """The ``command_id`` (field 2, a varint) of a serialized command, read from its first
    ``scan_fields`` top-level fields without parsing the rest; 0 if it is not there."""
    i, n = 0, len(data)

    def varint(j: int) -> tuple[int, int]:
        v, shift = 0, 0
        while j < n and shift < 70:
            b = data[j]
            v |= (b & 0x7F) << shift
            j += 1
            if not b & 0x80:
                return v, j
            shift += 7
        raise ValueError("truncated varint")

    try:
        for _ in range(scan_fields):
            if i >= n:
                return 0
            tag, i = varint(i)
            field, wire_type = tag >> 3, tag & 7
            if wire_type == 0:
                v, i = varint(i)
                if field == 2:
                    return v
            elif wire_type == 1:
                i += 8
            elif wire_type == 2:
                ln, i = varint(i)
                i += ln
            elif wire_type == 5:
                i += 4
            else:
                return 0
    except ValueError:
        return 0
    return 0


def check_positions(spec: RobotSpec, q: Sequence[float], what: str = "position") -> tuple[Verdict, Vec]:
    """7 finite values inside the position limits."""
    arr = np.asarray(list(q), dtype=float)
    n = len(spec.joint_names)
    if arr.shape != (n,):
        return Verdict(R.WRONG_DOF, f"{what}: {arr.size} values, expected {n}"), arr
    if not np.all(np.isfinite(arr)):
        bad = [i + 1 for i in range(n) if not np.isfinite(arr[i])]
        return Verdict(R.NOT_FINITE, f"{what}: joint(s) {bad} not finite"), arr
    low = arr < spec.lower - _POS_EPS
    high = arr > spec.upper + _POS_EPS
    if np.any(low | high):
        i = int(np.flatnonzero(low | high)[0])
        return Verdict(R.POSITION_LIMIT, f"{what}: joint {i + 1} = {arr[i]:.4f} rad outside "
                       f"[{spec.lower[i]:.4f}, {spec.upper[i]:.4f}]"), arr
    return OK, arr


def check_target(spec: RobotSpec, msg: robot_pb2.JointTarget) -> tuple[Verdict, Vec]:
    v, q = check_positions(spec, msg.position, "target")
    if v.ok and (not np.isfinite(msg.velocity_scale) or not 0.0 <= msg.velocity_scale <= 1.0):
        return Verdict(R.VELOCITY_LIMIT, f"velocity_scale {msg.velocity_scale} not in [0, 1]"), q
    return v, q


def check_guard(spec: RobotSpec, msg: robot_pb2.JointTrajectory) -> tuple[Verdict, GuardSpec | None]:
    """A trajectory's ``ContactGuard``: (OK, None) without one, (OK, spec) for a valid one, else a
    GUARD_RANGE refusal (a bridge with no kinematic model refuses every guard). On a robot with no
    external torque estimate (``spec.external_torque`` False) the force check is dropped and the
    verdict's text says so (a force-only guard then guards nothing: (OK ..., None))."""
    if not msg.HasField("guard"):
        return OK, None
    g = GuardSpec.from_msg(msg.guard)
    why = g.problem()
    if not why and spec.kinematics is None:
        why = "this bridge has no kinematic model of the arm: it cannot guard a move"
    if why:
        return Verdict(R.GUARD_RANGE, f"guard: {why}"), None
    if not spec.external_torque and g.force_threshold_n > 0:
        note = Verdict(R.REFUSAL_NONE, f"{GUARD_FORCE_UNAVAILABLE}: this robot reports no external torque estimate, "
                                       "so the guard's force check is off" +
                       ("; its lag check runs" if g.lag_threshold_m > 0 else " and nothing guards this move"))
        return note, g._replace(force_threshold_n=0.0) if g.lag_threshold_m > 0 else None
    return OK, g


def check_trajectory(spec: RobotSpec, msg: robot_pb2.JointTrajectory, q_now: Vec,
                     start_tol_rad: float = 0.05, slack: float = 1.05) -> tuple[Verdict, list[tuple[Vec, Vec | None, float]]]:
    """Check a trajectory; returns the verdict and the points as (q, dq or None, t) tuples."""
    pts: list[tuple[Vec, Vec | None, float]] = []
    if not msg.points:
        return Verdict(R.EMPTY, "trajectory has no points"), pts
    if len(msg.points) > MAX_TRAJECTORY_POINTS:
        return Verdict(R.TOO_LARGE, f"trajectory has {len(msg.points)} points; the bridge takes at most "
                       f"{MAX_TRAJECTORY_POINTS} (split it, or send a coarser one)"), pts
    t_prev = -1.0
    for i, p in enumerate(msg.points):
        v, q = check_positions(spec, p.position, f"point {i}")
        if not v.ok:
            return v, pts
        dq: Vec | None = None
        if len(p.velocity):
            dq = np.asarray(list(p.velocity), dtype=float)
            if dq.shape != q.shape:
                return Verdict(R.WRONG_DOF, f"point {i}: {dq.size} velocities, expected {q.size}"), pts
            if not np.all(np.isfinite(dq)):
                return Verdict(R.NOT_FINITE, f"point {i}: velocity not finite"), pts
            if np.any(np.abs(dq) > spec.max_velocity * slack):
                j = int(np.argmax(np.abs(dq) / spec.max_velocity))
                return Verdict(R.VELOCITY_LIMIT, f"point {i}: joint {j + 1} velocity {dq[j]:.3f} rad/s "
                               f"exceeds {spec.max_velocity[j]:.3f}"), pts
        t = float(p.time_from_start_s)
        if not np.isfinite(t) or t < 0 or t <= t_prev:
            return Verdict(R.TIME_NOT_INCREASING, f"point {i}: time {t} not after {t_prev}"), pts
        t_prev = t
        pts.append((q, dq, t))
    if np.max(np.abs(pts[0][0] - q_now)) > start_tol_rad and pts[0][2] <= 1e-9:
        j = int(np.argmax(np.abs(pts[0][0] - q_now)))
        return Verdict(R.START_TOO_FAR, f"first point is {abs(pts[0][0][j] - q_now[j]):.3f} rad from the current "
                       f"state at joint {j + 1} (tolerance {start_tol_rad} rad)"), pts
    # implied segment velocities and accelerations (from the current state for a delayed first point)
    chain = [(q_now, 0.0)] + [(q, t) for q, _, t in pts] if pts[0][2] > 1e-9 else [(q, t) for q, _, t in pts]
    v_prev = np.zeros_like(q_now)
    t_mid_prev = chain[0][1]
    for (qa, ta), (qb, tb) in zip(chain, chain[1:]):
        dt = tb - ta
        vel = (qb - qa) / dt
        if np.any(np.abs(vel) > spec.max_velocity * slack):
            j = int(np.argmax(np.abs(vel) / spec.max_velocity))
            return Verdict(R.VELOCITY_LIMIT, f"segment ending at t={tb:.3f} s needs {abs(vel[j]):.3f} rad/s at joint "
                           f"{j + 1} (limit {spec.max_velocity[j]:.3f})"), pts
        t_mid = 0.5 * (ta + tb)
        acc = (vel - v_prev) / max(t_mid - t_mid_prev, dt * 0.5)
        if np.any(np.abs(acc) > spec.max_acceleration * slack * 2.0):
            j = int(np.argmax(np.abs(acc) / spec.max_acceleration))
            return Verdict(R.ACCELERATION_LIMIT, f"segment ending at t={tb:.3f} s needs {abs(acc[j]):.2f} rad/s^2 "
                           f"at joint {j + 1} (limit {spec.max_acceleration[j]:.2f})"), pts
        v_prev, t_mid_prev = vel, t_mid
    return OK, pts


def check_stream(spec: RobotSpec, msg: robot_pb2.JointStreamTarget) -> tuple[Verdict, Vec, bool]:
    """A streamed target: a position inside the limits, or a velocity within the velocity limits.

    Returns (verdict, values, is_velocity).
    """
    has_p, has_v = len(msg.position) > 0, len(msg.velocity) > 0
    if has_p == has_v:
        return Verdict(R.MALFORMED, "a stream target gives either position or velocity"), np.zeros(0), has_v
    if has_p:
        v, q = check_positions(spec, msg.position, "stream position")
        return v, q, False
    dq = np.asarray(list(msg.velocity), dtype=float)
    n = len(spec.joint_names)
    if dq.shape != (n,):
        return Verdict(R.WRONG_DOF, f"stream velocity: {dq.size} values, expected {n}"), dq, True
    if not np.all(np.isfinite(dq)):
        return Verdict(R.NOT_FINITE, "stream velocity not finite"), dq, True
    if np.any(np.abs(dq) > spec.max_velocity):
        j = int(np.argmax(np.abs(dq) / spec.max_velocity))
        return Verdict(R.VELOCITY_LIMIT, f"stream velocity {dq[j]:.3f} rad/s at joint {j + 1} exceeds "
                       f"{spec.max_velocity[j]:.3f}"), dq, True
    return OK, dq, True


def check_gripper(spec: RobotSpec, msg: robot_pb2.GripperCommand) -> Verdict:
    G = robot_pb2.GripperCommand
    vals = [msg.width, msg.speed, msg.force, msg.epsilon_inner, msg.epsilon_outer]
    if not all(np.isfinite(vals)):
        return Verdict(R.NOT_FINITE, "gripper command has a non-finite value")
    if msg.mode not in (G.MOVE, G.GRASP, G.STOP, G.HOMING):
        return Verdict(R.MALFORMED, f"gripper mode {msg.mode} is not one of MOVE, GRASP, STOP, HOMING")
    if msg.mode in (G.MOVE, G.GRASP):
        if not 0.0 <= msg.width <= spec.gripper_max_width:
            return Verdict(R.GRIPPER_RANGE, f"width {msg.width} m outside [0, {spec.gripper_max_width}]")
        if not 0.0 < msg.speed <= 0.2:
            return Verdict(R.GRIPPER_RANGE, f"speed {msg.speed} m/s outside (0, 0.2]")
    if msg.mode == G.GRASP:
        if not 0.0 <= msg.force <= spec.gripper_max_force:
            return Verdict(R.GRIPPER_RANGE, f"force {msg.force} N outside [0, {spec.gripper_max_force}]")
        if msg.epsilon_inner < 0 or msg.epsilon_outer < 0:
            return Verdict(R.GRIPPER_RANGE, "epsilon_inner and epsilon_outer must be >= 0")
    return OK
