"""Joint reference generation at the control rate with ruckig (time-optimal, jerk-limited).

The tracker owns the reference state (position, velocity, acceleration) that the robot's joint
position controller follows. Goals:

- a target configuration: reach it time-optimally within velocity/acceleration/jerk limits;
- a trajectory: pass through its points at their times (ruckig with ``minimum_duration`` per
  segment, so it is synchronised to the schedule where the limits allow and late otherwise);
- stop: brake to zero velocity within limits (velocity interface), then hold;
- a guarded trajectory (:mod:`bridge.guard`): :meth:`TrajectoryTracker.check_contact`, each
  control period before :meth:`~TrajectoryTracker.tick`, brakes it the period contact is seen, and
  :meth:`~TrajectoryTracker.state` says why it stopped.

A new goal preempts the running one smoothly: ruckig starts from the current reference state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import ruckig

from bridge.guard import ContactGuard, GuardSpec, Trip
from bridge.interface import RobotSpec, Vec
from pickbus.v1 import robot_pb2

__all__ = ["TrajectoryTracker", "TrackerState", "prepare_trajectory"]

MS = robot_pb2.MotionState


class TrackerState(NamedTuple):
    command_id: int
    phase: robot_pb2.MotionState.Phase.ValueType
    progress: float          # 0..1
    time_remaining_s: float
    goal: Vec
    stop_cause: robot_pb2.MotionState.StopCause.ValueType = MS.STOP_CAUSE_UNSPECIFIED  #: a guard's stop
    contact_force_z_n: float = 0.0   #: N, F_z - baseline at a guard's stop
    contact_lag_m: float = 0.0       #: m, lag beyond its baseline at a guard's stop
    contact_stamp_ns: int = 0        #: robot clock, the period of a guard's stop


class TrajectoryTracker:
    """Reference generator for one arm. ``tick()`` once per control period of ``spec.control_period_s``."""

    def __init__(self, spec: RobotSpec, q0: Vec, arrive_tol_rad: float = 2e-3) -> None:
        self.spec = spec
        self.dt = spec.control_period_s
        n = len(spec.joint_names)
        self._otg = ruckig.Ruckig(n, self.dt)
        self._inp = ruckig.InputParameter(n)
        self._out = ruckig.OutputParameter(n)
        self._inp.max_velocity = spec.max_velocity.tolist()
        self._inp.max_acceleration = spec.max_acceleration.tolist()
        self._inp.max_jerk = spec.max_jerk.tolist()
        self.arrive_tol = arrive_tol_rad
        self.pos = np.array(q0, dtype=float)
        self.vel = np.zeros(n)
        self.acc = np.zeros(n)
        self._points: list[tuple[Vec, Vec, float]] = []
        self._seg = 0
        self._elapsed = 0.0
        self._duration = 0.0
        self._active = False
        self._stopping = False
        self._phase = MS.IDLE
        self._command_id = 0
        self._goal = self.pos.copy()
        self._stream_velocity = False
        self._timed = False
        #: the contact guard (needs the arm's kinematics: ``spec.kinematics``; None: guards refused)
        self.guard = ContactGuard(spec.kinematics) if spec.kinematics is not None else None
        self._trip: Trip | None = None

    # -- goals ---------------------------------------------------------------------------------
    def set_target(self, q_goal: Vec, command_id: int, velocity_scale: float = 1.0) -> None:
        scale = velocity_scale if 0.0 < velocity_scale <= 1.0 else 1.0
        self._start([(np.asarray(q_goal, float), np.zeros_like(self.pos), 0.0)], command_id, scale, timed=False)

    def set_trajectory(self, points: list[tuple[Vec, Vec | None, float]], command_id: int) -> None:
        """Points as (q, dq or None, t from start); missing velocities are estimated, last is 0."""
        self.start_prepared(prepare_trajectory(self.spec, points, self.pos), command_id)

    def start_prepared(self, pts: list[tuple[Vec, Vec, float]], command_id: int,
                       guard: GuardSpec | None = None) -> None:
        """Start a trajectory made by :func:`prepare_trajectory` (cheap: the per-point work is done);
        with ``guard``, :meth:`check_contact` stops it on contact (a tracker without kinematics has
        no guard: the bridge refuses guarded trajectories before they get here)."""
        self._stream_velocity = False
        self._start(pts, command_id, 1.0, timed=True)
        if self.guard is not None:
            self.guard.arm(guard)

    def check_contact(self, stamp_ns: int, q: Vec, tau_ext: Vec) -> Trip | None:
        """The control period's contact check of a running guarded trajectory, before :meth:`tick`:
        on contact it brakes (as :meth:`stop`) and returns the trip; None otherwise (no guard: free)."""
        g = self.guard
        if g is None or g.spec is None or not self._active or self._stopping:
            return None
        trip = g.check(stamp_ns, q, tau_ext, self.pos)
        if trip is not None:
            self.stop(self._command_id)
            self._trip = trip
        return trip

    def stream_position(self, q_goal: Vec, command_id: int) -> None:
        """A streamed position target: go there jerk-limited (the newest one replaces the goal)."""
        self.set_target(q_goal, command_id)

    def stream_velocity(self, dq: Vec, command_id: int) -> None:
        """A streamed velocity target: reach it within limits and keep moving at it until the next one.

        The arm brakes by itself before a position limit (the reference never runs into one).
        """
        self._inp.max_velocity = self.spec.max_velocity.tolist()
        self._inp.max_acceleration = self.spec.max_acceleration.tolist()
        self._velocity_goal(np.asarray(dq, float), command_id, stopping=False)
        self._goal = self.pos.copy()

    def stop(self, command_id: int) -> None:
        """Brake to standstill within limits, then hold."""
        self._velocity_goal(np.zeros_like(self.pos), command_id, stopping=True)

    def _velocity_goal(self, dq: Vec, command_id: int, stopping: bool) -> None:
        """Reach joint velocity ``dq`` (rad/s) on ruckig's velocity interface: braking or streaming."""
        self._new_goal()
        self._command_id = command_id
        self._active = True
        self._stopping = stopping
        self._stream_velocity = not stopping
        self._phase = MS.STOPPING if stopping else MS.MOVING
        self._inp.control_interface = ruckig.ControlInterface.Velocity
        self._inp.target_velocity = dq.tolist()
        self._inp.target_acceleration = [0.0] * len(self.pos)
        self._inp.minimum_duration = None
        self._sync_input()

    def hold(self, q: Vec) -> None:
        """Reset the reference to ``q`` at rest (after connect or a fault)."""
        self.pos = np.array(q, dtype=float)
        self.vel[:] = 0.0
        self.acc[:] = 0.0
        self._active = False
        self._phase = MS.IDLE
        self._goal = self.pos.copy()

    def _new_goal(self) -> None:
        """A new goal ends the running one's guard and its trip."""
        self._trip = None
        if self.guard is not None:
            self.guard.arm(None)

    def _start(self, pts: list[tuple[Vec, Vec, float]], command_id: int, scale: float, timed: bool) -> None:
        self._new_goal()
        self._points = pts
        self._seg = 0
        self._elapsed = 0.0
        self._timed = timed
        self._command_id = command_id
        self._goal = pts[-1][0].copy()
        self._duration = pts[-1][2] if timed else 0.0
        self._active = True
        self._stopping = False
        self._stream_velocity = False
        self._phase = MS.MOVING
        self._inp.control_interface = ruckig.ControlInterface.Position
        self._inp.max_velocity = (self.spec.max_velocity * scale).tolist()
        self._inp.max_acceleration = (self.spec.max_acceleration * scale).tolist()
        self._load_segment()

    def _load_segment(self) -> None:
        q, v, t = self._points[self._seg]
        self._inp.target_position = q.tolist()
        self._inp.target_velocity = v.tolist()
        self._inp.target_acceleration = [0.0] * len(q)
        self._inp.minimum_duration = max(t - self._elapsed, 0.0) if self._timed and t > self._elapsed else None
        self._sync_input()

    def _sync_input(self) -> None:
        self._inp.current_position = self.pos.tolist()
        self._inp.current_velocity = self.vel.tolist()
        self._inp.current_acceleration = self.acc.tolist()

    # -- control period ------------------------------------------------------------------------
    def tick(self) -> Vec:
        """Advance one control period; returns the new position reference (rad)."""
        if not self._active:
            return self.pos
        res = self._otg.update(self._inp, self._out)
        if res not in (ruckig.Result.Working, ruckig.Result.Finished):
            # invalid input cannot come from validated commands; brake as the safe fallback
            self.stop(self._command_id)
            res = self._otg.update(self._inp, self._out)
        self.pos = np.array(self._out.new_position)
        self.vel = np.array(self._out.new_velocity)
        self.acc = np.array(self._out.new_acceleration)
        self._out.pass_to_input(self._inp)
        self._elapsed += self.dt
        if self._stream_velocity:
            self._goal = self.pos.copy()
            if self._near_limit():
                self.stop(self._command_id)
            return self.pos
        if res == ruckig.Result.Finished:
            if self._stopping:
                self._active = False
                self._stopping = False
                self._phase = MS.STOPPED
                self._goal = self.pos.copy()
                self.vel[:] = 0.0
                self.acc[:] = 0.0
            elif self._seg + 1 < len(self._points):
                self._seg += 1
                self._load_segment()
            else:
                self._active = False
                self.vel[:] = 0.0
                self.acc[:] = 0.0
        return self.pos

    def _near_limit(self) -> bool:
        """Whether braking now (at the acceleration limit) is needed to stop inside the position limits."""
        a, j = self.spec.max_acceleration, self.spec.max_jerk
        brake = self.vel * np.abs(self.vel) / (2.0 * a) + self.vel * (a / j + 2 * self.dt)
        ahead = self.pos + brake
        return bool(np.any(ahead > self.spec.upper - 0.02) or np.any(ahead < self.spec.lower + 0.02))

    def phase_now(self, q_measured: Vec) -> tuple[int, int]:
        """``(command_id, phase)`` as :meth:`state` would report them (an arrival is taken the same
        way), without the rest: the control loop's per-period check for a change."""
        if self._phase == MS.MOVING and not self._active and \
                float(np.max(np.abs(q_measured - self._goal))) <= self.arrive_tol:
            self._phase = MS.ARRIVED
        return self._command_id, self._phase

    def state(self, q_measured: Vec) -> TrackerState:
        err = float(np.max(np.abs(q_measured - self._goal)))
        phase = self._phase
        if phase == MS.MOVING and not self._active:
            phase = MS.ARRIVED if err <= self.arrive_tol else MS.MOVING
            if phase == MS.ARRIVED:
                self._phase = MS.ARRIVED
        remaining = 0.0
        if self._active:
            remaining = 0.0 if self._stream_velocity else max(self._duration - self._elapsed, 0.0) if self._timed else \
                max(float(self._out.trajectory.duration) - float(self._out.time), 0.0)
        total = self._elapsed + remaining
        progress = 1.0 if not self._active else (self._elapsed / total if total > 0 else 0.0)
        trip = self._trip
        if trip is None:
            return TrackerState(self._command_id, phase, min(progress, 1.0), remaining, self._goal)
        return TrackerState(self._command_id, phase, min(progress, 1.0), remaining, self._goal, trip.cause,
                            trip.force_z_n, trip.lag_m, trip.stamp_ns)

    @property
    def active(self) -> bool:
        return self._active


def prepare_trajectory(spec: RobotSpec, points: list[tuple[Vec, Vec | None, float]],
                       q_from: Vec) -> list[tuple[Vec, Vec, float]]:
    """Fill in missing point velocities (central differences, clipped to the limits; the last is 0).

    ``points`` as (q, dq or None, t from start); ``q_from`` (rad, (7,)) is where the arm is, the
    start of a delayed first point. A first point at t = 0 is the current state and is dropped.
    Runs off the control loop (the bridge's intake thread): O(points) Python work.
    """
    qs = [p[0] for p in points]
    ts = [p[2] for p in points]
    vel: list[Vec] = []
    for i, (q, dq, t) in enumerate(points):
        if dq is not None:
            vel.append(dq)
        elif i == len(points) - 1 or i == 0 and t <= 1e-9:
            vel.append(np.zeros_like(q))
        else:
            prev_q, prev_t = (qs[i - 1], ts[i - 1]) if i > 0 else (q_from, 0.0)
            v = 0.5 * ((q - prev_q) / max(t - prev_t, 1e-9) + (qs[i + 1] - q) / max(ts[i + 1] - t, 1e-9))
            vel.append(np.clip(v, -spec.max_velocity, spec.max_velocity))
    pts = [(q, v, t) for q, v, t in zip(qs, vel, ts)]
    if pts and pts[0][2] <= 1e-9:
        pts = pts[1:] or pts  # the first point is the current state: start towards the second
    return pts
