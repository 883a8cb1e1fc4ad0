"""Motions for the strategy, all executed over the bus: joint moves, straight Cartesian lines,
guarded moves that stop on contact, and time-parameterised tracking paths.

Local kinematics (:mod:`pickbus.kin`) chooses joint goals (IK with a seed), plans the straight
lines and tracking paths (:mod:`pickbus.kin.dls_line`: damped least squares, minimum-jerk timing)
and turns the measured external joint torques into a TCP force; every motion goes to
the arm port (:mod:`.arm_port`): on the cell :class:`.arm_port.BusArmPort`, over the bus to the
robot bridge through :class:`pickbus.client.Arm` and the hand through :class:`pickbus.client.Gripper`;
in the in-process rig a port that steps the sim (:mod:`pickbus.testing.sim_motion`).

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
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import numpy.typing as npt

from pickbus.bus.counters import Counters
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

from .arm_port import GUARD_POLL_S, ArmPort, MotionFailed

__all__ = ["Motion", "MotionFailed", "GuardResult", "F64", "lag_threshold", "GUARD_POLL_S", "LAG_MARGIN_M", "LAG_TIME_S",
           "LOCAL_LAG_SLACK_M"]


_log = logging.getLogger("pickbus.strategy.motion")

#: A guarded move's lag threshold: LAG_MARGIN_M + LAG_TIME_S x speed (the sim's tracking lag of a
#: free vertical move was 2.6-3.1 mm at 0.03 m/s, i.e. ~0.09 s x speed, plus a margin).
LAG_MARGIN_M = 0.0025
LAG_TIME_S = 0.095
#: The client's own lag check (the second line in realtime, see
#: :meth:`.arm_port.ArmPort.follow_guarded`) trips only this far (m) past the threshold. A joint state
#: pairs the measured q with the reference sent in the same period, one period ahead of the reference
#: the bridge's guard compares with; at the threshold the client would see a trip a period before
#: the bridge and its halt could race the bridge's brake (seen once in CI, on a loaded machine). A
#: blocked descent at 0.03 m/s covers the slack in ~17 ms, so a bridge without the guard is still caught.
LOCAL_LAG_SLACK_M = 0.0005


def lag_threshold(max_speed: float) -> float:
    """Lag (m) past which a guarded move at ``max_speed`` m/s is taken as blocked."""
    return LAG_MARGIN_M + LAG_TIME_S * float(max_speed)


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
    """Motions of one arm through its port, planned by local kinematics. Every time is bus s."""

    def __init__(self, port: ArmPort, world: WorldConfig) -> None:
        self.port = port
        self.model = PandaModel.from_world(world)
        self.ik: IKSolver = make_solver("production", self.model)
        #: the joint limits every path keeps (rad, rad/s, rad/s^2)
        self.bounds = JointBounds(np.asarray(world.panda.joint_lower, float), np.asarray(world.panda.joint_upper, float),
                                  np.asarray(world.panda.velocity_limit, float),
                                  np.asarray(world.panda.acceleration_limit, float))

    @property
    def counters(self) -> Counters:
        """The counters of the service (or rig) the arm belongs to."""
        return self.port.counters

    @property
    def stop_event(self) -> threading.Event:
        return self.port.stop_event

    # -- state ---------------------------------------------------------------------------------

    def q(self) -> F64:
        """Measured joint angles (7,) rad."""
        return self.port.q()

    def tcp(self, q: npt.ArrayLike | None = None) -> F64:
        """``T_base_tcp`` by local FK at ``q`` (default: measured)."""
        return np.asarray(fk_tcp(self.q() if q is None else np.asarray(q, float), self.model), float)

    def tcp_force(self) -> F64 | None:
        """External force on the TCP (3,) N, base frame, from the latest joint state; None if unknown."""
        r = self.port.readings()
        if r is None or r.tau_ext is None or not np.all(np.isfinite(r.tau_ext)):
            return None
        return tcp_force(r.q, r.tau_ext, self.model)

    def mean_force(self, dur_s: float = 0.06) -> F64:
        """TCP force averaged over ``dur_s`` bus seconds."""
        acc = self.port.poll(dur_s, self.tcp_force)
        return np.mean(acc, axis=0) if acc else np.zeros(3)

    def tcp_lag(self) -> float:
        """How far (m, base z) the measured TCP is above the TCP of the reference the controller
        tracks; grows when a descent is blocked. 0 if unknown."""
        r = self.port.readings()
        if r is None or r.q_cmd is None:
            return 0.0
        return tcp_lag_z(r.q, r.q_cmd, self.model)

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
        """Joint move (time-optimal on the bridge), inside the joint limits."""
        self._check_stop()
        qq = np.clip(np.asarray(q, float), self.bounds.lower + 1e-4, self.bounds.upper - 1e-4)
        return self.port.move_joints(qq, velocity_scale=velocity_scale, timeout_s=timeout_s, wait=wait)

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
            self.counters.inc("line_fallback_joint")
            _log.info("no straight line, short joint move instead", extra=kv(error=str(exc), jump_rad=round(jump, 3)))
            self.joints(q, velocity_scale=min(1.0, velocity_scale))
            return
        self.follow(times, qs, wait=True)

    def guarded_line(self, T_goal: npt.ArrayLike, *, max_speed: float = 0.03, threshold_n: float = 3.0,
                     lag_m: float = 0.0, timeout_s: float = 15.0) -> GuardResult:
        """Straight line toward ``T_goal`` at <= ``max_speed`` m/s that stops on contact: the vertical
        TCP force changes by more than ``threshold_n`` N from its value before the move, or the measured
        TCP stays more than ``lag_m`` m above the tracked reference (blocked; this still works near
        the edge of the workspace, where the force estimate from joint torques loses the vertical).
        ``threshold_n`` 0 turns the force check off, ``lag_m`` 0 the lag check (not both);
        :func:`lag_threshold` gives one for a speed. The robot checks the same two conditions every
        control period (the trajectory's ``ContactGuard``) and brakes at once
        (:meth:`.arm_port.ArmPort.follow_guarded`)."""
        self._check_stop()
        f0 = self.mean_force(0.05)
        lag0 = self.tcp_lag() if lag_m > 0 else 0.0
        times, qs = self.plan_line(T_goal, velocity_scale=0.5, max_speed=max_speed)
        guard = R.ContactGuard(force_threshold_n=threshold_n, force_baseline_z_n=float(f0[2]),
                               lag_threshold_m=max(lag_m, 0.0), lag_baseline_m=lag0)
        local_lag = lag_m + LOCAL_LAG_SLACK_M if lag_m > 0 else 0.0   # the bridge's guard trips first
        stop = self.port.follow_guarded(times, qs, guard, lambda: self.guard_check(f0, threshold_n, lag0, local_lag),
                                        timeout_s)
        T = self.tcp()
        _log.debug("guarded line", extra=kv(contact=stop.contact, by=stop.by, dF_z=round(stop.dfz, 2),
                                            lag_max_mm=round(stop.lag_max * 1e3, 2), max_speed=max_speed))
        return GuardResult(stop.contact, T, stop.dfz, stop.t_contact, stop.lag_max, stop.by)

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
        0); with ``guard``, the robot stops it on contact. A path that does not arrive soon after its
        end is blocked (contact): it fails 4 s after its end."""
        self._check_stop()
        T_ = np.asarray(times, float) + t0_delay
        return self.port.follow(T_, np.asarray(qs, float), wait=wait, timeout_s=float(T_[-1]) + 4.0, guard=guard)

    def wait_motion(self, cid: int, timeout_s: float) -> bool:
        """Wait for motion ``cid`` to arrive (True) or the timeout (False)."""
        return self.port.wait_motion(cid, timeout_s)

    def halt(self) -> None:
        """Brake and hold (errors ignored: used on the way out)."""
        self.port.halt()

    def solve_remote(self, T: npt.ArrayLike, seed: npt.ArrayLike) -> F64:
        """IK by the kinematics service, seeded (raises what the service's client raises)."""
        return self.port.solve_remote(np.asarray(T, float), np.asarray(seed, float))

    def reacquire_lease(self) -> None:
        """Take the arm's lease again (PickbusError when another live holder keeps it)."""
        self.port.acquire_lease()

    # -- gripper -------------------------------------------------------------------------------

    def open(self, width: float = 0.08, speed: float = 0.1) -> float:
        return self.port.open(width, speed)

    def grasp(self, width: float, force: float = 40.0, speed: float = 0.1, eps: float = 0.01) -> bool:
        return self.port.grasp(width, force, speed, eps)

    def width(self) -> float:
        return self.port.width()

    def holding(self) -> bool:
        return self.port.holding()

    def sleep(self, dt_s: float) -> None:
        self.sleep_until(self.now() + max(0.0, dt_s), wall_timeout_s=max(5.0, dt_s * 30))

    def sleep_until(self, t_s: float, wall_timeout_s: float | None = None) -> None:
        self.port.sleep_until(t_s, wall_timeout_s)

    def now(self) -> float:
        return self.port.now()
