"""Static blocks, the report's two-stage method (section 2.2.1), closed-loop:

1. **Spot**: the camera ~0.33 m above the static platform; every own static block's coarse x, y.
2. **Hover and refine**: the camera ~17 cm above the coarse position; a second, closer look
   refines the pose. The grasp yaw is the block's
   edge axis with the larger horizontal projection, wrapped into [-pi/4, pi/4) (report eq. 8),
   from whichever face is up.
3. **Descend and grasp**: a fast line to just above the block, then a guarded line (a finger
   landing on the block stops it: retry with the wrist turned 90 deg), close, verify by width
   (report: the width must lie in the held band), lift.

Perceived poses are corrected with the current :class:`~.calibration.CameraCorrection`.
Failures return ``None`` with a reason; the state machine retries from a fresh observation.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from pickbus.client import Detections
from pickbus.log import kv
from pickbus.kin.poses import top_down_pose
from pickbus.geometry import grasp_yaw

from .calibration import CameraCorrection
from .geometry import F64, TeamGeometry
from .motion import Motion, MotionFailed
from .observe import look
from .stacking import HeldBlock

__all__ = ["StaticTarget", "spot_static", "pick_static", "GRASP_ABOVE_CENTRE"]

_log = logging.getLogger("pickbus.strategy.static")

#: The TCP closes this far above the (estimated) block centre (m): the pads grip the upper part and
#: the fingertips stay clear of the support even with a z error of a centimetre.
GRASP_ABOVE_CENTRE = 0.004


@dataclass(frozen=True)
class StaticTarget:
    """A static block to pick: name, corrected centre (3,), grasp yaw (rad), when it was seen."""

    name: str
    p: F64
    yaw: float
    t_s: float


def spot_static(motion: Motion, perceiver: Detections, geo: TeamGeometry, corr: CameraCorrection,
                exclude: set[str], distance: float = 0.33) -> list[StaticTarget]:
    """Observe the static platform from the spotting pose; own static blocks still on it."""
    c = geo.static_xyz
    top = float(c[2]) + geo.edge
    T = geo.tcp_for_camera_over(c[:2], top + distance)
    q = motion.solve(T)
    motion.joints(q)
    T_bc = motion.tcp(q) @ geo.T_ee_camera
    views = look(perceiver, frames=4, kind="static")
    out = []
    prefix = f"static_{geo.team}_"
    for name, v in views.items():
        if not name.startswith(prefix) or name in exclude:
            continue
        p = corr.correct(v.p, T_bc)
        if float(np.max(np.abs(p[:2] - c[:2]))) > geo.platform_half + 0.03 or abs(p[2] - (c[2] + 0.5 * geo.edge)) > 0.04:
            motion.counters.inc("static_off_platform")
            continue
        out.append(StaticTarget(name, p, v.yaw, v.t_s))
    # pick order: nearest to the goal side first (keeps the hand away from the other blocks)
    goal = geo.goal_xyz[:2]
    out.sort(key=lambda s: float(np.linalg.norm(s.p[:2] - goal)))
    motion.counters.inc("static_spotted", len(out))
    return out


def _yaw_options(yaw: float) -> list[float]:
    return [yaw, yaw + math.pi / 2 if yaw < 0 else yaw - math.pi / 2]


def pick_static(motion: Motion, perceiver: Detections, geo: TeamGeometry, corr: CameraCorrection,
                target: StaticTarget, look_distance: float = 0.17, refine: bool = True,
                z_fault: float = 0.0) -> tuple[HeldBlock | None, str]:
    """Hover, refine, descend, grasp, verify, lift (see the module doc). (held, "") or (None, why).
    ``refine=False``: the target already comes from a close look; grasp it as it is.
    ``z_fault``: test hook, added to the grasp height (a wrong observation: forces a miss)."""
    e = geo.edge
    p = target.p
    if not refine:
        return _descend_and_grasp(motion, geo, corr, target.name, p + [0.0, 0.0, z_fault], target.yaw, target.yaw, None)
    z_g = float(p[2]) + GRASP_ABOVE_CENTRE
    # second look: the camera centred above the coarse position, closer (the report's hover view)
    q_h = None
    for y in _yaw_options(target.yaw) + [0.0]:
        try:
            q_h = motion.solve(geo.tcp_for_camera_over(p[:2], float(p[2]) + 0.5 * e + look_distance, y))
            yaw = y
            break
        except MotionFailed:
            continue
    if q_h is None:
        return None, "no reachable second-look pose"
    motion.joints(q_h)
    T_bc = motion.tcp(q_h) @ geo.T_ee_camera
    views = look(perceiver, frames=4, kind="static")
    v = views.get(target.name)
    if v is None:
        motion.counters.inc("static_refine_missing")
        return None, f"not seen from the hover pose (saw {sorted(views)})"
    T_hat = np.eye(4)
    T_hat[:3, :3], T_hat[:3, 3] = v.R, v.p
    T_true = corr.correct_pose(T_hat, T_bc)
    p = T_true[:3, 3]
    if float(np.linalg.norm(p[:2] - target.p[:2])) > 0.04:
        motion.counters.inc("static_refine_jump")
        return None, "refined pose far from the coarse one (block moved?)"
    yaw_r = grasp_yaw(T_true[:3, :3])
    z_g = float(p[2]) + GRASP_ABOVE_CENTRE
    _log.info("static refined", extra=kv(block=target.name, x=round(float(p[0]), 4), y=round(float(p[1]), 4),
                                          z=round(float(p[2]), 4), yaw_deg=round(math.degrees(yaw_r), 1),
                                          up=v.up_face, frames=v.n))
    return _descend_and_grasp(motion, geo, corr, target.name, p + [0.0, 0.0, z_fault], yaw_r, yaw, q_h)


def _descend_and_grasp(motion: Motion, geo: TeamGeometry, corr: CameraCorrection, name: str, p: F64,
                       yaw_r: float, yaw_prev: float, q_h: F64 | None) -> tuple[HeldBlock | None, str]:
    """From above the block at ``p`` (corrected centre): guarded descent with the grasp yaw (or the
    other one if a finger lands on the block), grasp, verify the width, lift."""
    e = geo.edge
    z_g = float(p[2]) + GRASP_ABOVE_CENTRE
    opts = _yaw_options(yaw_r)
    if abs(((yaw_prev - opts[0]) + math.pi) % (2 * math.pi) - math.pi) > math.pi / 4:
        opts.reverse()  # keep the wrist branch already chosen when it is equivalent
    for attempt, y in enumerate(opts):
        T_above = top_down_pose(float(p[0]), float(p[1]), z_g + 0.04, y)
        try:
            q_a = motion.solve(T_above, q_h)
        except MotionFailed:
            continue
        motion.joints(q_a)
        g = motion.guarded_line(top_down_pose(float(p[0]), float(p[1]), z_g, y), max_speed=0.08, threshold_n=4.0)
        if g.contact:
            # a finger landed on the block: the offset is along this closing axis; turn the wrist
            motion.counters.inc("grasp_blocked")
            _log.info("finger touched the block on the way down", extra=kv(block=name, dFz=round(g.dF_z, 2),
                                                                             attempt=attempt))
            T_up = g.T_tcp.copy()
            T_up[2, 3] += 0.04
            motion.line(T_up, velocity_scale=0.6)
            continue
        ok = motion.grasp(e, force=40.0)
        T_lift = top_down_pose(float(p[0]), float(p[1]), z_g + 0.10, y)
        if not ok:
            motion.counters.inc("grasp_failed")
            motion.open()
            motion.line(T_lift, velocity_scale=0.8)
            return None, f"grasp closed outside the band (width {motion.width():.4f} m)"
        motion.line(T_lift, velocity_scale=0.8, max_speed=0.6)
        if not motion.holding():
            motion.counters.inc("grasp_lost_on_lift")
            motion.open()
            return None, "block lost while lifting"
        motion.counters.inc("grasp_ok")
        return HeldBlock(name, "static", np.array([0.0, 0.0, GRASP_ABOVE_CENTRE]),
                         centred=corr.calibrated, z_known=corr.calibrated), ""
    return None, "no grasp yaw could descend"
