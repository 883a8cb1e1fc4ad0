"""The arm port: what the strategy's :class:`.motion.Motion` acts on (readings, commands, time).

:class:`ArmPort` is the small interface between the motion layer's planning (IK, straight lines,
guarded moves, the force estimate: :mod:`.motion`) and one arm with its hand. :class:`BusArmPort`
is the cell's: every command goes over the bus to the robot bridge through
:class:`pickbus.client.Arm` and :class:`pickbus.client.Gripper`, every wait is on the bus clock.
The in-process rig's port steps a :class:`~bridge.sim.physics.SimCell` directly
(:class:`pickbus.testing.sim_motion.SimArmPort`), so stacking routines run on physics without a bus.

Units: rad, rad/s, N m for the arm; m, m/s, N for the hand; bus s for every time and timeout.
Joint paths are ``times`` (N,) s from now and ``qs`` (N, 7) rad, the first row the current state.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from abc import ABC, abstractmethod
from typing import Callable, NamedTuple, TypeVar

import numpy as np

from pickbus.bus import keys
from pickbus.bus.counters import Counters
from pickbus.bus.lockstep import next_state_ns
from pickbus.bus.node import Node
from pickbus.client import Arm, Gripper, MotionError
from pickbus.errors import BusTimeout, CodedError, PickbusError
from pickbus.geometry import FloatArray as F64
from pickbus.log import kv
from pickbus.v1 import robot_pb2 as R
from pickbus.world.config import WorldConfig

__all__ = ["ArmPort", "BusArmPort", "MotionFailed", "JointReadings", "GuardStop", "GuardCheck", "GUARD_POLL_S",
           "GUARD_CAUSES"]

_log = logging.getLogger("pickbus.strategy.motion")
T = TypeVar("T")

#: bus seconds between the polls of a guarded move and of a force average (100 Hz; the joint state
#: comes at 500 Hz): contact is seen within one poll, 0.3 mm at a 0.03 m/s descent
GUARD_POLL_S = 0.01
#: a bridge guard's stop cause -> GuardStop.by
GUARD_CAUSES = {R.MotionState.CONTACT_FORCE: "force", R.MotionState.CONTACT_LAG: "lag"}

#: one poll of a guarded move: (what stopped it: "force" | "lag" | "", vertical force change (N),
#: lag beyond the baseline (m)); see :meth:`.motion.Motion.guard_check`
GuardCheck = Callable[[], tuple[str, float, float]]


class MotionFailed(CodedError):
    """A motion or a gripper action failed; ``code`` says which step (move, line, ik, execute,
    gripper, stopped)."""


class JointReadings(NamedTuple):
    """The arm's latest joint state: measured ``q``, external torques ``tau_ext`` (None: unknown)
    and the reference the controller tracks ``q_cmd`` (None: unknown), rad / N m, (7,) each."""

    q: F64
    tau_ext: F64 | None
    q_cmd: F64 | None


class GuardStop(NamedTuple):
    """How a guarded path ended: ``contact`` (and ``by``: "force" | "lag"), the vertical force
    change ``dfz`` (N) and the largest lag ``lag_max`` (m) seen, ``t_contact`` (bus s: the
    contact, else the end), and ``braked`` (the robot's own guard stopped it)."""

    contact: bool
    by: str
    dfz: float
    lag_max: float
    t_contact: float
    braked: bool


class ArmPort(ABC):
    """One arm and its hand as the motion layer uses them (see the module doc)."""

    #: counters of the service (or rig) the port belongs to
    counters: Counters
    #: set to stop: every wait returns early and motions refuse
    stop_event: threading.Event

    # -- time ----------------------------------------------------------------------------------
    @abstractmethod
    def now(self) -> float:
        """Bus time, s."""

    @abstractmethod
    def sleep_until(self, t_s: float, wall_timeout_s: float | None = None) -> None:
        """Wait until bus time ``t_s``."""

    @abstractmethod
    def poll(self, dur_s: float, read: Callable[[], T | None]) -> list[T]:
        """``read()`` at every poll for ``dur_s`` bus s (the ones that were not None)."""

    # -- readings ------------------------------------------------------------------------------
    @abstractmethod
    def q(self) -> F64:
        """Measured joint angles (7,) rad."""

    @abstractmethod
    def readings(self) -> JointReadings | None:
        """The latest joint state (None before the first)."""

    # -- commands ------------------------------------------------------------------------------
    @abstractmethod
    def move_joints(self, q: F64, *, velocity_scale: float, timeout_s: float, wait: bool) -> int:
        """A joint move to ``q`` (inside the limits); its command id."""

    @abstractmethod
    def follow(self, times: F64, qs: F64, *, wait: bool, timeout_s: float,
               guard: R.ContactGuard | None = None) -> int:
        """Follow a timed joint path; its command id."""

    @abstractmethod
    def follow_guarded(self, times: F64, qs: F64, guard: R.ContactGuard, check: GuardCheck,
                       timeout_s: float) -> GuardStop:
        """Follow a timed joint path that stops on contact (``guard``, and ``check`` where the port
        polls itself); braked at the contact."""

    @abstractmethod
    def wait_motion(self, cid: int, timeout_s: float) -> bool:
        """Wait for motion ``cid`` to arrive (True) or the timeout (False)."""

    @abstractmethod
    def halt(self) -> None:
        """Brake and hold (errors ignored)."""

    @abstractmethod
    def solve_remote(self, T_base_tcp: F64, seed: F64) -> F64:
        """IK by the cell's kinematics service (7,) rad; MotionFailed("ik") when none."""

    @abstractmethod
    def acquire_lease(self) -> None:
        """Take the arm's exclusive lease (again); PickbusError when another live holder keeps it."""

    # -- hand ----------------------------------------------------------------------------------
    @abstractmethod
    def open(self, width: float, speed: float) -> float:
        """Move the fingers to ``width`` (m); the width reached."""

    @abstractmethod
    def grasp(self, width: float, force: float, speed: float, eps: float) -> bool:
        """Grasp at ``width`` ± ``eps`` (m) with ``force`` (N); whether an object is held."""

    @abstractmethod
    def width(self) -> float:
        """The fingers' opening (m; NaN if unknown)."""

    @abstractmethod
    def holding(self) -> bool:
        """Whether the hand holds an object."""


class BusArmPort(ArmPort):
    """The cell's arm ``team`` over the bus (see the module doc); holds the arm's lease."""

    def __init__(self, node: Node, team: str, world: WorldConfig, *, stop: threading.Event | None = None) -> None:
        self.node = node
        self.counters = node.counters
        self.stop_event = stop or threading.Event()
        self.arm = Arm(node, team, kin_timeout_s=5.0)
        self.hand = Gripper(node, team, timeout_s=6.0)
        #: rad/s (7,): a path's pass-through velocities stay below 95 % of it
        self.vel_limit = np.asarray(world.panda.velocity_limit, float)
        try:   # hold the arm's exclusive lease (renewed by our liveliness token); commands carry its id
            self.arm.lease.acquire()
        except PickbusError as exc:   # the first motion asks again
            _log.warning("arm lease not acquired", extra=kv(error=str(exc)))
        self._js = node.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=team)
        self._ms = node.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=1, arm=team)

    # -- time ----------------------------------------------------------------------------------
    def now(self) -> float:
        return self.node.clock.now()

    def sleep_until(self, t_s: float, wall_timeout_s: float | None = None) -> None:
        self.node.clock.sleep_until(t_s, wall_timeout_s=wall_timeout_s)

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
        # under lockstep the bridge's periodic motion state (its grid, pickbus.bus.lockstep.STATE_HZ)
        # calls for no barrier step: a wait it would end ends at the grid's next point instead
        grid = next_state_ns(clock.now_ns()) if clock.lockstep else None
        clock.wait(lambda: ms.latest() is not ms0 or self.stop_event.is_set(),
                   timeout_s=left if poll_s is None else min(poll_s, left), on=(ms.key,),
                   wall_timeout_s=None if clock.lockstep else 0.05, until_ns=grid)
        return not (clock.closed or self.stop_event.is_set()) and t_end - clock.now() >= 1e-6

    def poll(self, dur_s: float, read: Callable[[], T | None]) -> list[T]:
        acc: list[T] = []
        clock = self.node.clock
        t_end = clock.now() + dur_s
        wall_end = time.monotonic() + 2.0
        while clock.now() < t_end and (clock.lockstep or time.monotonic() < wall_end):
            v = read()
            if v is not None:
                acc.append(v)
            if not self._next_poll(t_end):
                break
        return acc

    # -- readings ------------------------------------------------------------------------------
    def q(self) -> F64:
        return np.asarray(self.arm.state(timeout_s=5.0).q, float)

    def readings(self) -> JointReadings | None:
        m = self._js.latest()
        if m is None or len(m.position) != 7:
            return None
        tau = np.asarray(m.effort_ext, float) if len(m.effort_ext) == 7 else None
        q_cmd = np.asarray(m.position_cmd, float) if len(m.position_cmd) == 7 else None
        return JointReadings(np.asarray(m.position, float), tau, q_cmd)

    # -- commands ------------------------------------------------------------------------------
    def _check_stop(self) -> None:
        if self.stop_event.is_set():
            raise MotionFailed("stopped", "service is stopping")

    def move_joints(self, q: F64, *, velocity_scale: float, timeout_s: float, wait: bool) -> int:
        self._check_stop()
        try:
            return self.arm.move_to_joints(q, velocity_scale=velocity_scale, timeout_s=timeout_s, wait=wait)
        except (MotionError, BusTimeout) as exc:
            raise MotionFailed("move", str(exc)) from None

    def follow(self, times: F64, qs: F64, *, wait: bool, timeout_s: float,
               guard: R.ContactGuard | None = None) -> int:
        """Send the path as a JointTrajectory (pass-through velocities by central differences,
        clipped below the velocity limit; the first point dropped when it is now)."""
        self._check_stop()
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
                                                      time_from_start_s=float(t)))
        if traj.points[0].time_from_start_s <= 1e-9:
            del traj.points[0]  # the current state: start toward the next point
        try:
            return self.arm.execute(traj, timeout_s=timeout_s, wait=wait)
        except (MotionError, BusTimeout) as exc:
            raise MotionFailed("execute", str(exc)) from None

    def follow_guarded(self, times: F64, qs: F64, guard: R.ContactGuard, check: GuardCheck,
                       timeout_s: float) -> GuardStop:
        """The bridge checks the guard every control period and brakes at once; this loop sees
        that stop on the motion state. In realtime it also runs ``check`` itself every
        :data:`GUARD_POLL_S` (a second line, for a bridge whose answer comes late); under lockstep
        the only bridge is the sim, which checks every physics step and publishes the stop in that
        step, so the loop just waits for the motion state (a poll would be a barrier of the whole
        match every 10 ms)."""
        clock = self.node.clock
        cid = self.follow(times, qs, wait=False, guard=guard, timeout_s=float(times[-1]) + 4.0)
        t_end = clock.now() + min(timeout_s, float(times[-1]) + 3.0)
        wall_end = time.monotonic() + timeout_s * 20 + 10
        contact, braked, by, dfz, lag, lag_max = False, False, "", 0.0, 0.0, 0.0
        local = not clock.lockstep
        while True:
            ms = self._ms.latest()  # motion state of the line: stopped on contact by the bridge? arrived?
            if ms is not None and ms.command_id == cid and ms.stop_cause in GUARD_CAUSES:
                contact, braked, by = True, True, GUARD_CAUSES[ms.stop_cause]
                dfz, lag = ms.contact_force_z_n, ms.contact_lag_m
                lag_max = max(lag_max, lag)
                self.counters.inc(f"guard_stop_{by}")
                break
            if ms is not None and ms.command_id == cid and ms.phase in (R.MotionState.ARRIVED, R.MotionState.STOPPED):
                break
            if local:
                by, dfz, lag = check()
                lag_max = max(lag_max, lag)
                if by:  # seen here before the bridge said so (a bridge without the guard, or a race)
                    contact = True
                    self.counters.inc(f"guard_local_{by}")
                    break
            if clock.now() > t_end or self.stop_event.is_set() or (local and time.monotonic() > wall_end):
                break
            self._next_poll(t_end, GUARD_POLL_S if local else None)
        t_c = clock.now()
        if braked and ms is not None and ms.contact_stamp_ns:
            t_c = ms.contact_stamp_ns * 1e-9
        elif contact:
            self.halt()
        return GuardStop(contact, by, dfz, lag_max, t_c, braked)

    def wait_motion(self, cid: int, timeout_s: float) -> bool:
        def arrived() -> bool:
            ms = self._ms.latest()
            return ms is not None and ms.command_id == cid and ms.phase in (R.MotionState.ARRIVED, R.MotionState.STOPPED)

        lockstep = self.node.clock.lockstep
        self.node.clock.wait(lambda: arrived() or self.stop_event.is_set(), timeout_s=timeout_s, on=(self._ms.key,),
                             wall_timeout_s=None if lockstep else timeout_s * 20 + 10)
        return arrived()

    def halt(self) -> None:
        try:
            self.arm.stop(timeout_s=3.0)
        except PickbusError as exc:
            _log.info("stop failed", extra=kv(error=str(exc)))

    def solve_remote(self, T_base_tcp: F64, seed: F64) -> F64:
        return np.asarray(self.arm.ik(T_base_tcp, seed=list(map(float, seed))), float)

    def acquire_lease(self) -> None:
        self.arm.lease.acquire()

    # -- hand ----------------------------------------------------------------------------------
    def open(self, width: float, speed: float) -> float:
        try:
            return self.hand.move(width, speed)
        except PickbusError as exc:
            raise MotionFailed("gripper", str(exc)) from None

    def grasp(self, width: float, force: float, speed: float, eps: float) -> bool:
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
