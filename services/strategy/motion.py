"""Motions for the strategy, all executed over the bus: joint moves, straight Cartesian lines,
guarded moves that stop on contact, and time-parameterised tracking paths.

Local kinematics (:mod:`pickbus.kin`) chooses joint goals (IK with a seed), plans the straight
lines and tracking paths (:mod:`pickbus.kin.dls_line`: damped least squares, minimum-jerk timing)
and turns the measured external joint torques into a TCP force; every motion goes to
the robot bridge through :class:`pickbus.client.Arm` and the hand through
:class:`pickbus.client.Gripper`.

Contact sensing: ``JointState.effort_ext`` (external joint torques, N m) is mapped to a TCP wrench
``F = pinv(J^T) tau`` (base frame, :mod:`pickbus.kin.contact`); a guarded move stops when the
vertical force departs from its value before the move by more than a threshold (e.g. a held block
touching the stack top), or when the TCP is held above its reference (a blocked descent). The
bridge checks both every control period (the trajectory's ``ContactGuard``) and brakes the period
contact is seen; the strategy watches the motion state for that stop, and checks the same readings
itself at each poll as a second line.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import numpy.typing as npt

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.client import Arm, Gripper, KinematicsError, MotionError
from pickbus.errors import BusTimeout, CodedError, PickbusError
from pickbus.geometry import FloatArray as F64
from pickbus.log import kv
from pickbus.kin.contact import tcp_force, tcp_lag_z
from pickbus.kin.dls_line import DlsLineError, JointBounds, dls_path, plan_dls_line
from pickbus.kin.fk import fk_tcp
from pickbus.kin.ik import IKSolver, make_solver
from pickbus.kin.panda import PandaModel
from pickbus.kin.poses import top_down_pose
from pickbus.v1 import robot_pb2 as R
from pickbus.world.config import WorldConfig

__all__ = ["Motion", "MotionFailed", "GuardResult", "F64", "lag_threshold", "GUARD_POLL_S", "LAG_MARGIN_M", "LAG_TIME_S"]


_log = logging.getLogger("pickbus.strategy.motion")

#: A guarded move's lag threshold: LAG_MARGIN_M + LAG_TIME_S x speed (the sim's tracking lag of a
#: free vertical move was 2.6-3.1 mm at 0.03 m/s, i.e. ~0.09 s x speed, plus a margin).
#: bus seconds between the polls of a guarded move and of a force average (100 Hz; the joint state
#: comes at 500 Hz): contact is seen within one poll, 0.3 mm at a 0.03 m/s descent
GUARD_POLL_S = 0.01
#: a bridge guard's stop cause -> GuardResult.by
GUARD_CAUSES = {R.MotionState.CONTACT_FORCE: "force", R.MotionState.CONTACT_LAG: "lag"}
LAG_MARGIN_M = 0.0025
LAG_TIME_S = 0.095


def lag_threshold(max_speed: float) -> float:
    """Lag (m) past which a guarded move at ``max_speed`` m/s is taken as blocked."""
    return LAG_MARGIN_M + LAG_TIME_S * float(max_speed)


class MotionFailed(CodedError):
    """A motion could not be planned, was refused, or did not arrive (``code`` says which)."""


@dataclass(frozen=True)
class GuardResult:
    """Outcome of a guarded move: ``contact`` (stopped on a force or on tracking lag), TCP pose where
    it stopped, the force change at the stop (N, base z), and the bus time of the contact."""

    contact: bool
    T_tcp: F64
    dF_z: float
    t_s: float
    lag_m: float = 0.0  #: largest lag of the TCP behind its reference during the move (m; 0 if not checked)
    by: str = ""        #: what stopped it: "force" | "lag" | "" (no contact)


class Motion:
    """Bus motions of one arm plus local IK. Every timeout is bus (sim) seconds."""

    def __init__(self, node: Node, team: str, world: WorldConfig, *, stop: threading.Event | None = None) -> None:
        self.node = node
        self.team = team
        self.arm = Arm(node, team, kin_timeout_s=5.0)
        self.hand = Gripper(node, team, timeout_s=6.0)
        try:   # hold the arm's exclusive lease (renewed by our liveliness token); commands carry its id
            self.arm.lease.acquire()
        except PickbusError as exc:   # the first motion asks again
            _log.warning("arm lease not acquired", extra=kv(error=str(exc)))
        self.model = PandaModel.from_world(world)
        self.ik: IKSolver = make_solver("production", self.model)
        self.vel_limit = np.asarray(world.panda.velocity_limit, float)
        self.acc_limit = np.asarray(world.panda.acceleration_limit, float)
        self.lower = np.asarray(world.panda.joint_lower, float)
        self.upper = np.asarray(world.panda.joint_upper, float)
        self.bounds = JointBounds(self.lower, self.upper, self.vel_limit, self.acc_limit)
        self.stop_event = stop or threading.Event()
        self._js = node.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=team)
        self._ms = node.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=1, arm=team)

    # -- state ---------------------------------------------------------------------------------

    def q(self) -> F64:
        """Measured joint angles (7,) rad."""
        return np.asarray(self.arm.state(timeout_s=5.0).q, float)

    def tcp(self, q: npt.ArrayLike | None = None) -> F64:
        """``T_base_tcp`` by local FK at ``q`` (default: measured)."""
        return np.asarray(fk_tcp(self.q() if q is None else np.asarray(q, float), self.model), float)

    def tcp_force(self) -> F64 | None:
        """External force on the TCP (3,) N, base frame, from the latest joint state; None if unknown."""
        m = self._js.latest()
        if m is None or len(m.effort_ext) != 7 or len(m.position) != 7:
            return None
        tau = np.asarray(m.effort_ext, float)
        if not np.all(np.isfinite(tau)):
            return None
        return tcp_force(np.asarray(m.position, float), tau, self.model)

    def mean_force(self, dur_s: float = 0.06) -> F64:
        """TCP force averaged over ``dur_s`` bus seconds."""
        acc: list[F64] = []
        t_end = self.node.clock.now() + dur_s
        wall_end = time.monotonic() + 2.0
        while self.node.clock.now() < t_end and (self.node.clock.lockstep or time.monotonic() < wall_end):
            f = self.tcp_force()
            if f is not None:
                acc.append(f)
            if not self._next_poll(t_end):
                break
        return np.mean(acc, axis=0) if acc else np.zeros(3)

    def _next_poll(self, t_end: float, poll_s: float | None = GUARD_POLL_S) -> bool:
        """Wait one guard poll (``poll_s`` bus seconds; None: no poll) or for a new motion state, at
        most until bus time ``t_end``; False once the clock is closed, ``t_end`` passed or a stop is
        asked. A fixed poll, not every joint state: under lockstep a wait woken by the 500 Hz joint
        state would make every physics step a barrier."""
        clock, ms = self.node.clock, self._ms
        left = t_end - clock.now()
        if left < 1e-6:  # within a microsecond of the end (float seconds): the end, not a zero wait
            return False
        ms0 = ms.latest()
        clock.wait(lambda: ms.latest() is not ms0 or self.stop_event.is_set(),
                   timeout_s=left if poll_s is None else min(poll_s, left), on=(ms.key,),
                   wall_timeout_s=None if clock.lockstep else 0.05)
        return not (clock.closed or self.stop_event.is_set()) and t_end - clock.now() >= 1e-6

    # -- IK ------------------------------------------------------------------------------------

    @staticmethod
    def seed_for(T: npt.ArrayLike) -> F64:
        """Canonical IK seed for a (near) top-down TCP pose: joint 1 toward the target, joint 3 at
        0 (keeps clear of the q2 ~ 0 shoulder singularity, where q1 and q3 trade off), elbow bent,
        joint 7 matching the TCP yaw."""
        Ta = np.asarray(T, float)
        q1 = math.atan2(float(Ta[1, 3]), float(Ta[0, 3]))
        yaw = math.atan2(float(Ta[1, 0]), float(Ta[0, 0]))
        q7 = (math.pi / 4 + q1 - yaw + math.pi) % (2 * math.pi) - math.pi
        return np.array([q1, 0.35, 0.0, -2.2, 0.0, 2.55, q7])

    def solve(self, T: npt.ArrayLike, seed: npt.ArrayLike | None = None) -> F64:
        """IK near ``seed`` (default: the canonical seed of the pose); raises MotionFailed("ik", ...)."""
        Ta = np.asarray(T, float)
        s = self.seed_for(Ta) if seed is None else np.asarray(seed, float)
        r = self.ik.solve(Ta, s)
        if not r.ok and seed is not None:
            r = self.ik.solve(Ta, self.seed_for(Ta))
        if not r.ok:
            raise MotionFailed("ik", f"{r.code.name}: {r.message}")
        return np.asarray(r.q, float)

    def solve_top_down(self, xyz: Sequence[float], yaws: Sequence[float], seed: npt.ArrayLike | None = None
                       ) -> tuple[F64, float]:
        """First reachable yaw (in the given order of preference) for a top-down TCP at ``xyz``."""
        last = ""
        for yaw in yaws:
            T = top_down_pose(float(xyz[0]), float(xyz[1]), float(xyz[2]), float(yaw))
            try:
                return self.solve(T, seed), float(yaw)
            except MotionFailed as exc:
                last = str(exc)
        raise MotionFailed("ik", f"no top-down solution at {np.round(np.asarray(xyz, float), 3).tolist()}: {last}")

    # -- motions -------------------------------------------------------------------------------

    def _check_stop(self) -> None:
        if self.stop_event.is_set():
            raise MotionFailed("stopped", "service is stopping")

    def joints(self, q: npt.ArrayLike, *, velocity_scale: float = 1.0, timeout_s: float = 20.0, wait: bool = True) -> int:
        """Joint move (time-optimal on the bridge)."""
        self._check_stop()
        qq = np.clip(np.asarray(q, float), self.lower + 1e-4, self.upper - 1e-4)
        try:
            return self.arm.move_to_joints(qq, velocity_scale=velocity_scale, timeout_s=timeout_s, wait=wait)
        except (MotionError, BusTimeout) as exc:
            raise MotionFailed("move", str(exc)) from None

    def pose(self, T: npt.ArrayLike, *, velocity_scale: float = 1.0, seed: npt.ArrayLike | None = None,
             timeout_s: float = 20.0) -> F64:
        """Joint move to a TCP pose (local IK near ``seed``); returns the joint goal."""
        q = self.solve(T, seed)
        self.joints(q, velocity_scale=velocity_scale, timeout_s=timeout_s)
        return q

    def plan_line(self, T: npt.ArrayLike, *, max_speed: float = 0.25, velocity_scale: float = 0.6,
                  start: npt.ArrayLike | None = None, step_m: float = 0.004) -> tuple[F64, F64]:
        """A straight TCP line from ``start`` (default: measured q) to ``T``
        (:func:`pickbus.kin.dls_line.plan_dls_line`: damped least squares every ``step_m``, a
        minimum-jerk profile within ``max_speed`` m/s and the scaled joint limits). Returns
        (times (N,), q (N, 7)); MotionFailed("line") when no continuous path exists."""
        q0 = self.q() if start is None else np.asarray(start, float)
        try:
            return plan_dls_line(q0, T, self.model, self.bounds, max_speed=max_speed,
                                 velocity_scale=velocity_scale, step_m=step_m)
        except DlsLineError as exc:
            raise MotionFailed(exc.code, exc.message) from None

    def path_through(self, q0: F64, poses: list[F64]) -> list[F64]:
        """The joint path ``[q0, ...]`` through TCP ``poses`` (:func:`pickbus.kin.dls_line.dls_path`);
        MotionFailed("line") when it leaves the workspace or a step is singular."""
        try:
            return dls_path(q0, poses, self.model, self.bounds.lower, self.bounds.upper)
        except DlsLineError as exc:
            raise MotionFailed(exc.code, exc.message) from None

    def line(self, T: npt.ArrayLike, *, velocity_scale: float = 0.6, max_speed: float = 0.25,
             timeout_s: float = 20.0, fallback_joint: bool = True, max_joint_jump: float = 0.6) -> None:
        """Straight TCP line to ``T``; if no continuous path exists, a joint move to the pose solved
        near the current configuration, only when it is close in joint space (no sweeping)."""
        self._check_stop()
        try:
            times, qs = self.plan_line(T, velocity_scale=velocity_scale, max_speed=max_speed)
        except MotionFailed as exc:
            if not fallback_joint:
                raise
            q0 = self.q()
            q = self.solve(T, q0)
            jump = float(np.max(np.abs(q - q0)))
            if jump > max_joint_jump:
                raise MotionFailed("line", f"{exc}; joint fallback would move {jump:.2f} rad") from None
            self.node.counters.inc("line_fallback_joint")
            _log.info("no straight line, short joint move instead", extra=kv(error=str(exc), jump_rad=round(jump, 3)))
            self.joints(q, velocity_scale=min(1.0, velocity_scale))
            return
        self.follow(times, qs, wait=True)

    def execute(self, traj: R.JointTrajectory, *, timeout_s: float = 30.0, wait: bool = True) -> int:
        self._check_stop()
        try:
            return self.arm.execute(traj, timeout_s=timeout_s, wait=wait)
        except (MotionError, BusTimeout) as exc:
            raise MotionFailed("execute", str(exc)) from None

    def halt(self) -> None:
        """Brake and hold (errors ignored: used on the way out)."""
        try:
            self.arm.stop(timeout_s=3.0)
        except PickbusError as exc:
            _log.info("stop failed", extra=kv(error=str(exc)))

    def tcp_lag(self) -> float:
        """How far (m, base z) the measured TCP is above the TCP of the reference the controller
        tracks; grows when a descent is blocked. 0 if unknown."""
        m = self._js.latest()
        if m is None or len(m.position) != 7 or len(m.position_cmd) != 7:
            return 0.0
        return tcp_lag_z(m.position, m.position_cmd, self.model)

    def guarded_line(self, T_goal: npt.ArrayLike, *, max_speed: float = 0.03, threshold_n: float = 3.0,
                     lag_m: float = 0.0, timeout_s: float = 15.0) -> GuardResult:
        """Straight line toward ``T_goal`` at <= ``max_speed`` m/s that stops on contact: the vertical
        TCP force changes by more than ``threshold_n`` N from its value before the move, or the measured
        TCP stays more than ``lag_m`` m above the tracked reference (blocked; this still works near
        the edge of the workspace, where the force estimate from joint torques loses the vertical).
        ``threshold_n`` 0 turns the force check off, ``lag_m`` 0 the lag check (not both);
        :func:`lag_threshold` gives one for a speed.
        The bridge checks the same two conditions every control period (the trajectory's
        ``ContactGuard``) and brakes at once; this loop sees that stop on the motion state. In
        realtime it also polls the two conditions itself every :data:`GUARD_POLL_S` (a second line,
        for a bridge whose answer comes late); under lockstep the only bridge is the sim, which
        checks every physics step and publishes the stop in that step, so the loop just waits for
        the motion state (a poll would be a barrier of the whole match every 10 ms)."""
        self._check_stop()
        f0 = self.mean_force(0.05)
        lag0 = self.tcp_lag() if lag_m > 0 else 0.0
        times, qs = self.plan_line(T_goal, velocity_scale=0.5, max_speed=max_speed)
        guard = R.ContactGuard(force_threshold_n=threshold_n, force_baseline_z_n=float(f0[2]),
                               lag_threshold_m=max(lag_m, 0.0), lag_baseline_m=lag0)
        cid = self.follow(times, qs, wait=False, guard=guard)
        t_end = self.node.clock.now() + min(timeout_s, float(times[-1]) + 3.0)
        wall_end = time.monotonic() + timeout_s * 20 + 10
        contact, dfz, lag, by = False, 0.0, 0.0, ""
        lag_max = 0.0
        local = not self.node.clock.lockstep  # poll the guard here too (see above)
        braked = False  # the bridge's guard stopped the line (no stop command needed)
        while True:
            ms = self._ms.latest()  # motion state of the line: stopped on contact by the bridge? arrived?
            if ms is not None and ms.command_id == cid and ms.stop_cause in GUARD_CAUSES:
                contact, braked, by = True, True, GUARD_CAUSES[ms.stop_cause]
                dfz, lag = ms.contact_force_z_n, ms.contact_lag_m
                lag_max = max(lag_max, lag)
                self.node.counters.inc(f"guard_stop_{by}")
                break
            if ms is not None and ms.command_id == cid and ms.phase in (R.MotionState.ARRIVED, R.MotionState.STOPPED):
                break
            if local:
                by, dfz, lag = self.guard_check(f0, threshold_n, lag0, lag_m)
                lag_max = max(lag_max, lag)
                if by:  # seen here before the bridge said so (a bridge without the guard, or a race)
                    contact = True
                    self.node.counters.inc(f"guard_local_{by}")
                    break
            if (self.node.clock.now() > t_end or self.stop_event.is_set()
                    or (local and time.monotonic() > wall_end)):
                break
            self._next_poll(t_end, GUARD_POLL_S if local else None)
        t_c = self.node.clock.now()
        if braked and ms is not None and ms.contact_stamp_ns:
            t_c = ms.contact_stamp_ns * 1e-9
        elif contact:
            self.halt()
        T = self.tcp()
        _log.debug("guarded line", extra=kv(contact=contact, by=by, dF_z=round(dfz, 2), lag_mm=round(lag * 1e3, 2),
                                            lag_max_mm=round(lag_max * 1e3, 2), max_speed=max_speed))
        return GuardResult(contact, T, dfz, t_c, lag_max, by)

    def guard_check(self, f0: F64, threshold_n: float, lag0: float, lag_m: float) -> tuple[str, float, float]:
        """One poll of a guarded move: (what stopped it: "force" | "lag" | "", vertical force change
        from ``f0`` (N), lag beyond ``lag0`` (m; 0 when ``lag_m`` is 0, which turns the check off))."""
        dfz, lag = 0.0, 0.0
        f = self.tcp_force() if threshold_n > 0 else None   # 0: the force check off
        if f is not None:
            dfz = float(f[2] - f0[2])
            if abs(dfz) > threshold_n:
                return "force", dfz, lag
        if lag_m > 0:  # two FKs per poll: only when the lag check is on
            lag = self.tcp_lag() - lag0
            if lag > lag_m:
                return "lag", dfz, lag
        return "", dfz, lag

    def follow(self, times: npt.ArrayLike, qs: npt.ArrayLike, *, t0_delay: float = 0.0,
               wait: bool = False, guard: R.ContactGuard | None = None) -> int:
        """Send a time-parameterised joint path (``times`` from now, s; first point may be later than
        0); with ``guard``, the bridge stops it on contact."""
        T_ = np.asarray(times, float)
        Q = np.asarray(qs, float)
        V = np.zeros_like(Q)
        if len(T_) > 2:
            V[1:-1] = (Q[2:] - Q[:-2]) / (T_[2:] - T_[:-2])[:, None]
        # never hand the bridge a pass-through velocity at (or over) the limit
        V = np.clip(V, -0.95 * self.vel_limit, 0.95 * self.vel_limit)
        traj = R.JointTrajectory()
        if guard is not None:
            traj.guard.CopyFrom(guard)
        for t, q, v in zip(T_, Q, V):
            traj.points.append(R.JointTrajectoryPoint(position=q.tolist(), velocity=v.tolist(),
                                                      time_from_start_s=float(t + t0_delay)))
        if traj.points[0].time_from_start_s <= 1e-9:
            del traj.points[0]  # the current state: start toward the next point
        # a path that does not arrive soon after its end is blocked (contact): fail fast
        return self.execute(traj, wait=wait, timeout_s=float(T_[-1]) + 4.0)

    def wait_motion(self, cid: int, timeout_s: float) -> bool:
        """Wait for motion ``cid`` to arrive (True) or the timeout (False)."""
        def arrived() -> bool:
            ms = self._ms.latest()
            return ms is not None and ms.command_id == cid and ms.phase in (R.MotionState.ARRIVED, R.MotionState.STOPPED)

        lockstep = self.node.clock.lockstep
        self.node.clock.wait(lambda: arrived() or self.stop_event.is_set(), timeout_s=timeout_s, on=(self._ms.key,),
                             wall_timeout_s=None if lockstep else timeout_s * 20 + 10)
        return arrived()

    # -- gripper -------------------------------------------------------------------------------

    def open(self, width: float = 0.08, speed: float = 0.1) -> float:
        try:
            return self.hand.move(width, speed)
        except PickbusError as exc:
            raise MotionFailed("gripper", str(exc)) from None

    def grasp(self, width: float, force: float = 40.0, speed: float = 0.1, eps: float = 0.01) -> bool:
        try:
            return self.hand.grasp(width, speed=speed, force=force, epsilon_inner=eps, epsilon_outer=eps)
        except PickbusError as exc:
            raise MotionFailed("gripper", str(exc)) from None

    def width(self) -> float:
        try:
            return float(self.hand.state(timeout_s=3.0).width)
        except PickbusError:
            return math.nan

    def holding(self) -> bool:
        try:
            return self.hand.is_grasped()
        except PickbusError:
            return False

    def sleep(self, dt_s: float) -> None:
        self.node.clock.sleep(dt_s, wall_timeout_s=max(5.0, dt_s * 30))

    def now(self) -> float:
        return self.node.clock.now()
