"""The contact guard of a guarded trajectory, as the bridge's control step runs it (no bus).

A guarded trajectory brakes the control period its contact is seen, and the motion state says why
and with what readings; below the threshold it runs on; a new goal clears the guard; a guard the
bridge cannot take is refused GUARD_RANGE with its reason. The bus side (a blocked descent on the
real sim, stopped by the bridge) is ``test_motion_guard``; bad guards over the bus, ``test_sim_bridge``.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from bridge import limits
from bridge.guard import GuardSpec
from bridge.sim.robot import spec_from_world
from bridge.tracker import TrajectoryTracker, prepare_trajectory
from pickbus.kin.contact import tcp_force
from pickbus.kin.fk import jacobian
from pickbus.kin.panda import NEUTRAL_Q, PandaModel
from pickbus.v1 import robot_pb2 as R
from pickbus.world.config import load_world

SPEC = spec_from_world(load_world(), 0.002)
MODEL = PandaModel.from_world(load_world())
MS = R.MotionState
Q0 = np.asarray(NEUTRAL_Q, float)


def _tau_for(q: np.ndarray, fz: float) -> np.ndarray:
    """External joint torques of a vertical TCP force ``fz`` (N) at ``q``: tau = J^T F."""
    J = jacobian(q, MODEL)
    return np.asarray(J.T @ np.array([0.0, 0.0, fz, 0.0, 0.0, 0.0]), float)


def _guarded(tracker: TrajectoryTracker, force_n: float = 3.0, baseline: float = 0.0) -> None:
    goal = Q0 + np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0])
    pts = prepare_trajectory(SPEC, [(goal, None, 2.0)], tracker.pos)
    tracker.start_prepared(pts, 7, GuardSpec(force_n, baseline, 0.0, 0.0))


def test_a_contact_brakes_the_trajectory_in_that_control_period() -> None:
    assert SPEC.kinematics == MODEL
    assert abs(tcp_force(Q0, _tau_for(Q0, -5.0), MODEL)[2] + 5.0) < 1e-6   # the estimate inverts J^T
    tr = TrajectoryTracker(SPEC, Q0)
    _guarded(tr, force_n=3.0, baseline=-1.0)
    for i in range(50):   # 2.9 N from the baseline: under the threshold, it runs on
        assert tr.check_contact(i, tr.pos, _tau_for(tr.pos, -3.9)) is None
        tr.tick()
    assert tr.state(tr.pos).phase == MS.MOVING
    trip = tr.check_contact(50, tr.pos, _tau_for(tr.pos, -4.5))   # 3.5 N: contact
    assert trip is not None and trip.cause == MS.CONTACT_FORCE and abs(trip.force_z_n + 3.5) < 1e-6
    st = tr.state(tr.pos)
    assert st.phase == MS.STOPPING and st.command_id == 7 and st.stop_cause == MS.CONTACT_FORCE
    assert st.contact_stamp_ns == 50
    for _ in range(500):
        tr.tick()
        if not tr.active:
            break
    st = tr.state(tr.pos)
    assert st.phase == MS.STOPPED and st.stop_cause == MS.CONTACT_FORCE   # the stop still says why
    assert tr.check_contact(600, tr.pos, _tau_for(tr.pos, -50.0)) is None   # a guard trips once
    tr.set_target(Q0, 8)   # a new goal: no guard, no cause
    assert tr.state(tr.pos).stop_cause == MS.STOP_CAUSE_UNSPECIFIED
    assert tr.check_contact(601, tr.pos, _tau_for(tr.pos, -50.0)) is None


def test_a_guard_the_bridge_cannot_take_is_refused_with_its_reason() -> None:
    def verdict(guard: R.ContactGuard, spec: object = SPEC) -> limits.Verdict:
        msg = R.JointTrajectory(command_id=1, guard=guard)
        return limits.check_guard(spec, msg)[0]   # type: ignore[arg-type]

    assert limits.check_guard(SPEC, R.JointTrajectory(command_id=1)) == (limits.OK, None)   # no guard: fine
    ok, g = limits.check_guard(SPEC, R.JointTrajectory(guard=R.ContactGuard(force_threshold_n=3.0)))
    assert ok.ok and g is not None and g.force_threshold_n == 3.0
    for guard, words in ((R.ContactGuard(force_threshold_n=float("nan")), "not finite"),
                         (R.ContactGuard(force_threshold_n=1e9), "force_threshold_n"),
                         (R.ContactGuard(lag_threshold_m=-0.01), "lag_threshold_m"),
                         (R.ContactGuard(), "both thresholds 0")):
        v = verdict(guard)
        assert v.code == R.GUARD_RANGE and words in v.message, v
    v = verdict(R.ContactGuard(force_threshold_n=3.0), dataclasses.replace(SPEC, kinematics=None))
    assert v.code == R.GUARD_RANGE and "no kinematic model" in v.message
