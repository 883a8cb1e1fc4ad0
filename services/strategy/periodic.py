"""Periodic turntable policy: the report's baseline ("fixed-position periodic grabbing", 2.3).

The hand waits at a fixed capture pose on the turntable, radius ~0.24 m on the line from the disk
centre to the robot base, at block-centre height, fingers open, with the report's downward
orientation R_grab = diag(1, -1, -1) (fingers closing along the radial direction). It is reached
through the report's joint waypoints q_ready -> q_wp1 -> q_wp2 (joint moves), its IK solved by the
kinematics service from the seed q_wp2. There it closes and opens periodically: close and hold 0.5 s,
check the finger width (a block is held when it lies in 0.040..0.060 m), otherwise open and wait
1.5 s; up to 8 cycles per descent, then lift and descend again. No vision, no prediction: the
capture point is the NOMINAL turntable geometry, as in the report.

A captured block is held at an unknown offset along the finger axis (the report's stack-lean
lesson), so it is re-centred (set down and re-grasped turned 90 deg) before it is stacked.
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from pickbus.errors import PickbusError
from pickbus.log import kv
from pickbus.geometry import make_pose
from pickbus.kin.poses import R_DOWN

from .geometry import F64, TeamGeometry
from .motion import Motion, MotionFailed
from .stacking import HeldBlock

__all__ = ["capture_poses", "approach_capture", "capture_cycles", "leave_capture", "CLOSE_HOLD_S", "OPEN_WAIT_S",
           "MAX_CYCLES", "CAPTURE_RADIUS"]

_log = logging.getLogger("pickbus.strategy.periodic")

CLOSE_HOLD_S = 0.5
OPEN_WAIT_S = 1.5
MAX_CYCLES = 8
CAPTURE_RADIUS = 0.24
HOVER_DZ = 0.10
LIFT_DZ = 0.15


def capture_poses(geo: TeamGeometry, r: float = CAPTURE_RADIUS) -> tuple[F64, F64, F64]:
    """(T_hover, T_pick, T_lift) of the report (2.3.3): R_grab = diag(1, -1, -1) at the capture point."""
    p = geo.capture_point(r)
    return (make_pose(R_DOWN, p + [0, 0, HOVER_DZ]), make_pose(R_DOWN, p), make_pose(R_DOWN, p + [0, 0, LIFT_DZ]))


def approach_capture(motion: Motion, geo: TeamGeometry) -> F64:
    """q_ready -> q_wp1 -> q_wp2 (joint moves, as the report), IK of T_hover on the kinematics
    service seeded by q_wp2, then down to T_pick. Returns q_hover."""
    wps = geo.waypoints_to_turntable()
    T_hover, T_pick, _ = capture_poses(geo)
    for w in wps:
        motion.joints(w)
    try:
        q_hover = motion.solve_remote(T_hover, wps[-1])
    except PickbusError as exc:  # the service refused: local IK from the same seed
        motion.counters.inc("periodic_ik_local")
        _log.info("kinematics service IK failed, local IK", extra=kv(error=str(exc)))
        q_hover = motion.solve(T_hover, wps[-1])
    motion.joints(q_hover)
    motion.open()
    for _ in range(4):  # a block under the fingers stops the descent: lift, let it pass, retry
        g = motion.guarded_line(T_pick, max_speed=0.15, threshold_n=4.0)
        if not g.contact:
            return q_hover
        motion.counters.inc("periodic_descent_blocked")
        motion.line(T_hover, velocity_scale=0.6)
        motion.sleep(1.5)
    raise MotionFailed("blocked", "the capture descent kept landing on blocks")


def capture_cycles(motion: Motion, geo: TeamGeometry, stop: threading.Event, deadline_s: float,
                   cycles: int = MAX_CYCLES) -> bool:
    """Close/hold/check/open/wait up to ``cycles`` times; True when a block is held (width band)."""
    lo, hi = geo.held_band
    for k in range(cycles):
        if stop.is_set() or motion.now() > deadline_s:
            return False
        motion.grasp(geo.edge, speed=0.2, force=40.0, eps=0.01)
        motion.sleep(CLOSE_HOLD_S)
        w = motion.width()
        motion.counters.inc("periodic_cycles")
        if lo <= w <= hi:
            motion.counters.inc("periodic_captures")
            _log.info("periodic capture", extra=kv(cycle=k + 1, width=round(w, 4)))
            return True
        motion.open(0.08, speed=0.2)
        motion.sleep(OPEN_WAIT_S)
    return False


def leave_capture(motion: Motion, geo: TeamGeometry, holding: bool) -> HeldBlock | None:
    """Lift to T_lift and come back through q_wp2 -> q_wp1 -> q_ready; the held block (if any)."""
    _, _, T_lift = capture_poses(geo)
    motion.line(T_lift, velocity_scale=0.6, max_speed=0.3)
    held = None
    if holding and motion.holding():
        # name unknown without vision: the width says "a block"; offset along the fingers unknown
        held = HeldBlock("dynamic_?", "dynamic", np.array([0.0, 0.0, 0.0]), centred=False, z_known=False)
    for w in reversed(geo.waypoints_to_turntable()):
        motion.joints(w)
    return held
