"""The contact guard of a guarded trajectory (``JointTrajectory.guard``), checked in the control step.

A guarded move stops on contact the control period the contact is seen, as the robot's own contact
reflex would, not when a client next reads the joint state: a client that reads the state at 100 Hz
saw a held block touch a stack up to 10 ms late, enough to push a tall stack over. The bridge's
control loop (the sim's step, the gateway's control process) calls :meth:`ContactGuard.check` each
period while a guarded trajectory runs; a trip brakes the trajectory (the tracker's stop) and the
motion state says ``STOPPED`` with the :class:`Trip`'s cause and readings.

The readings are :func:`pickbus.kin.contact.tcp_force` and :func:`~pickbus.kin.contact.tcp_lag_z`,
the ones a client computes, so a guard on the bridge and a check in the client agree.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from bridge.interface import Vec
from pickbus.kin.contact import tcp_force, tcp_lag_z
from pickbus.kin.panda import PandaModel
from pickbus.v1 import robot_pb2

__all__ = ["GuardSpec", "Trip", "ContactGuard", "MAX_FORCE_THRESHOLD_N", "MAX_LAG_THRESHOLD_M"]

MS = robot_pb2.MotionState
#: the largest thresholds a guard may ask for (N, m): beyond them it is no guard
MAX_FORCE_THRESHOLD_N = 100.0
MAX_LAG_THRESHOLD_M = 0.1


class GuardSpec(NamedTuple):
    """A checked ``ContactGuard`` (see robot.proto): thresholds 0 = that check off; N, m, base z."""

    force_threshold_n: float
    force_baseline_z_n: float
    lag_threshold_m: float
    lag_baseline_m: float

    @classmethod
    def from_msg(cls, g: robot_pb2.ContactGuard) -> "GuardSpec":
        return cls(float(g.force_threshold_n), float(g.force_baseline_z_n), float(g.lag_threshold_m),
                   float(g.lag_baseline_m))

    def problem(self) -> str:
        """Why this guard cannot be taken ("" if it can)."""
        if not all(math.isfinite(v) for v in self):
            return "a guard value is not finite"
        if not 0.0 <= self.force_threshold_n <= MAX_FORCE_THRESHOLD_N:
            return f"force_threshold_n {self.force_threshold_n:g} N outside [0, {MAX_FORCE_THRESHOLD_N:g}]"
        if not 0.0 <= self.lag_threshold_m <= MAX_LAG_THRESHOLD_M:
            return f"lag_threshold_m {self.lag_threshold_m:g} m outside [0, {MAX_LAG_THRESHOLD_M:g}]"
        if abs(self.force_baseline_z_n) > 10 * MAX_FORCE_THRESHOLD_N or abs(self.lag_baseline_m) > 1.0:
            return "a guard baseline is out of range"
        if self.force_threshold_n == 0.0 and self.lag_threshold_m == 0.0:
            return "a guard with both thresholds 0 checks nothing (leave the guard unset)"
        return ""


class Trip(NamedTuple):
    """A guard's stop: its cause (``MotionState.StopCause``), F_z - baseline (N), lag beyond its
    baseline (m) and the robot-clock stamp of the control period (ns)."""

    cause: "robot_pb2.MotionState.StopCause.ValueType"
    force_z_n: float
    lag_m: float
    stamp_ns: int


class ContactGuard:
    """Checks one running guard per control period: about 0.1 ms of FK, Jacobian and a 6x7 least
    squares, only while a guarded trajectory runs."""

    def __init__(self, model: PandaModel) -> None:
        self.model = model
        self.spec: GuardSpec | None = None

    def arm(self, spec: GuardSpec | None) -> None:
        """Check ``spec`` from now on (None: no guard)."""
        self.spec = spec

    def check(self, stamp_ns: int, q: Vec, tau_ext: Vec, q_ref: Vec) -> Trip | None:
        """One control period: the trip if contact is seen now (the guard is then disarmed)."""
        g = self.spec
        if g is None:
            return None
        dfz = lag = 0.0
        cause = MS.STOP_CAUSE_UNSPECIFIED
        if g.force_threshold_n > 0 and np.all(np.isfinite(tau_ext)):
            dfz = float(tcp_force(q, tau_ext, self.model)[2]) - g.force_baseline_z_n
            if abs(dfz) > g.force_threshold_n:
                cause = MS.CONTACT_FORCE
        if cause == MS.STOP_CAUSE_UNSPECIFIED and g.lag_threshold_m > 0:
            lag = tcp_lag_z(q, q_ref, self.model) - g.lag_baseline_m
            if lag > g.lag_threshold_m:
                cause = MS.CONTACT_LAG
        if cause == MS.STOP_CAUSE_UNSPECIFIED:
            return None
        self.spec = None
        return Trip(cause, dfz, lag, stamp_ns)
