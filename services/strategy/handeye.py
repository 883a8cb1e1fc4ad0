"""Hand-eye check with the first block: the arm makes a ground truth, the camera is fitted to it.

With the first block in the hand (grasped from an uncorrected view):

1. Set it down on the stack site with a guarded descent (the contact gives the platform top).
2. Open, turn the wrist 90 deg, re-grasp at the same TCP x, y: the first grasp centred the block
   along one finger axis, the second along the other, so the block now sits exactly under the
   TCP. Open and lift.
3. Close the fingers and touch the block's top face with a guarded descent: its top height is the
   TCP height at contact minus the fingertip depth (a hand fact).
4. Look at the block from a few camera poses (two heights, off-centre views) and fit the camera
   mounting error (:class:`~.calibration.CameraCorrection`) to these known positions.

The block stays where it is: it is the bottom of the stack, at a position known to the
millimetre. Costs about 8 s of match time once; every later grasp and place is then centred.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from pickbus.geometry import wrap_grasp_yaw
from pickbus.client import Detections
from pickbus.log import kv
from pickbus.kin.poses import top_down_pose

from .calibration import CameraCorrection
from .geometry import FINGERTIP_BELOW_TCP, TeamGeometry
from .motion import Motion, MotionFailed
from .stacking import HeldBlock, PlacedBlock, StackModel, look_at, tcp_yaw

__all__ = ["calibrate_with_first_block", "LOOKS"]

_log = logging.getLogger("pickbus.strategy.handeye")

#: (camera distance above the block top, dx, dy) of the calibration looks (m).
LOOKS = ((0.14, 0.0, 0.0), (0.26, 0.0, 0.0), (0.18, 0.06, 0.05), (0.2, -0.05, -0.05))


def calibrate_with_first_block(motion: Motion, perceiver: Detections, geo: TeamGeometry, stack: StackModel,
                               held: HeldBlock, corr: CameraCorrection) -> tuple[bool, str]:
    """Run the procedure of the module doc; the block becomes stack block 1. (ok, why)."""
    e = geo.edge
    site = stack.site
    o = held.offset_tcp
    yaw0 = tcp_yaw(motion.tcp())
    z_contact = stack.goal_top_z + 0.5 * e + float(o[2])
    T_hover = top_down_pose(float(site[0]), float(site[1]), z_contact + 0.12, yaw0)
    motion.pose(T_hover)
    motion.line(top_down_pose(float(site[0]), float(site[1]), z_contact + 0.03, yaw0), velocity_scale=0.6)
    g = motion.guarded_line(top_down_pose(float(site[0]), float(site[1]), z_contact - 0.025, yaw0), max_speed=0.05)
    if not g.contact:
        return False, "no contact with the goal platform"
    x, y, z_tcp = (float(v) for v in g.T_tcp[:3, 3])
    motion.open(min(0.08, e + 0.015), speed=0.03)
    # lift the pads clear of the block top before turning the wrist (its corners sweep wider)
    z_clear = z_tcp + 0.045
    motion.line(top_down_pose(x, y, z_clear, yaw0), velocity_scale=0.5)
    motion.open(0.08, speed=0.1)
    done = False
    yaw1 = yaw0
    for turn in (math.pi / 2, -math.pi / 2):
        T_g = top_down_pose(x, y, z_tcp + 0.003, yaw0 + turn)
        try:
            motion.solve(T_g)
            q_c = motion.solve(top_down_pose(x, y, z_clear, yaw0 + turn))
        except MotionFailed:
            continue
        motion.joints(q_c, velocity_scale=0.8)
        motion.line(T_g, velocity_scale=0.5, max_speed=0.15)
        if not motion.grasp(e, force=30.0):
            w = motion.width()
            motion.open(0.08)
            return False, f"centring re-grasp failed (width {w:.4f} m)"
        motion.open(min(0.08, e + 0.015), speed=0.03)
        done = True
        yaw1 = yaw0 + turn
        break
    if not done:
        return False, "no reachable wrist turn"
    T_c = motion.tcp()
    x, y = float(T_c[0, 3]), float(T_c[1, 3])
    # touch the top face with closed fingers
    motion.line(top_down_pose(x, y, z_tcp + 0.05, yaw1), velocity_scale=0.6)
    motion.open(0.0, speed=0.1)
    g2 = motion.guarded_line(top_down_pose(x, y, z_tcp - 0.01, yaw1), max_speed=0.03, threshold_n=2.0)
    if not g2.contact:
        return False, "no contact with the block top"
    top = float(g2.T_tcp[2, 3]) - FINGERTIP_BELOW_TCP
    stack.goal_top_z, stack.goal_measured = top - e, True
    motion.line(top_down_pose(x, y, top + 0.06, yaw1), velocity_scale=0.6)
    motion.open(0.08, speed=0.1)
    truth = np.array([x, y, top - 0.5 * e])
    seen = 0
    for d, dx, dy in LOOKS:
        res = look_at(motion, perceiver, geo, truth[:2], top, d, dx, dy, frames=2)
        if res is None:
            continue
        views, T_bc = res
        v = views.get(held.name)
        if v is None:
            continue
        corr.add(v.p, T_bc, truth, (1.0, 1.0, 1.0))
        seen += 1
    if seen < 2:
        motion.counters.inc("calibration_too_few_views")
        stack.blocks.append(PlacedBlock(held.name, held.kind, truth[:2].copy(), top, wrap_grasp_yaw(yaw1)))
        return False, f"block seen in only {seen} calibration views"
    raw = [float(np.linalg.norm(o_.p_hat - o_.p_true)) for o_ in corr.observations]
    rms = corr.fit()
    stack.blocks.append(PlacedBlock(held.name, held.kind, truth[:2].copy(), top, wrap_grasp_yaw(yaw1)))
    stack.site = np.array([x, y, stack.goal_top_z])
    motion.counters.inc("calibrated")
    _log.info("camera calibrated", extra=kv(views=seen, raw_err_mm=round(1000 * float(np.mean(raw)), 1),
                                             rms_after_mm=round(rms * 1000, 2), goal_top=round(stack.goal_top_z, 4),
                                             **corr.summary()))
    return True, "calibrated"
