"""Confirm the stack from perception after every placement, notice a topple, and rebuild.

:func:`check_stack` looks at the stack top (the camera straight above it, as close as the arm
reaches; the top of a stack too tall for that along a tilted optical axis from the base side) and
reads the looks with :func:`.observe.stack_from_views`: the stack stands when a block rests flat on
the axis at the believed top level (its pose then replaces the model's top); it toppled when it
does not and a block of the stack is seen lying off it, or when a second look from the base side
also finds the highest block on the axis lower than believed. A toppled stack's model keeps its
standing part; the blocks seen lying flat around it (:class:`.static.StaticTarget`, corrected) are
candidates to rebuild from, and with nothing standing the stack moves to a free spot of the goal
platform (:func:`free_site`). A stack higher than believed (a block left on it by a step that
failed, e.g. a calibration cut short) is adopted into the model ("grown").

:func:`rebuild_scores_more` is the choice after a topple: the next fallen block is picked like a
static block when its points per second (value x altitude / FALLEN_PICK_S) are at least the
turntable's (20 x altitude / INTERCEPT_S while turntable blocks are left).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from pickbus.client import Detections
from pickbus.log import kv

from .calibration import CameraCorrection
from .geometry import F64, TeamGeometry, hand_pose
from .motion import Motion, MotionFailed
from .observe import BlockView, StackSighting, kind_of, look, stack_from_views
from .stacking import TALL_STACK_Z, PlacedBlock, StackModel, look_at, reachable_camera_distance
from .static import StaticTarget

__all__ = ["StackCheck", "check_stack", "rise_beside", "find_fallen", "free_site", "rebuild_scores_more", "FALLEN_PICK_S",
           "INTERCEPT_S"]

_log = logging.getLogger("pickbus.strategy.rebuild")

#: Typical sim seconds from a free hand to a fallen block placed on the stack (look, pick, place).
FALLEN_PICK_S = 14.0
#: Typical sim seconds per turntable block (observe, wait, intercept, place) in the bench logs.
INTERCEPT_S = 18.0


@dataclass
class StackCheck:
    """Outcome of :func:`check_stack`: ``verdict`` "confirmed" | "toppled" | "grown" | "unseen", the count
    believed before and found standing, the top block seen, the blocks seen lying flat off the
    stack, why (for the transition log) and when (bus s)."""

    verdict: str
    believed: int
    standing: int
    top: str | None
    why: str
    t_s: float
    fallen: list[StaticTarget] = field(default_factory=list)


def corrected(views_T: tuple[dict[str, BlockView], F64] | None, corr: CameraCorrection) -> dict[str, tuple[F64, F64]]:
    """Corrected (centre (3,), R (3x3)) of each block of one look (``look_at``'s result)."""
    if views_T is None:
        return {}
    views, T_bc = views_T
    out: dict[str, tuple[F64, F64]] = {}
    for name, v in views.items():
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = v.R, v.p
        Tc = corr.correct_pose(T, T_bc)
        out[name] = (Tc[:3, 3].copy(), Tc[:3, :3].copy())
    return out


def _near_goal(geo: TeamGeometry, p: F64, radius: float = 0.4) -> bool:
    """Near the goal platform and not on the static platform or the turntable (m)."""
    if float(np.linalg.norm(p[:2] - geo.goal_xyz[:2])) > radius:
        return False
    if float(np.max(np.abs(p[:2] - geo.static_xyz[:2]))) < geo.platform_half + 0.02 and p[2] > geo.static_xyz[2]:
        return False
    return float(np.linalg.norm(p[:2] - geo.turntable_xyz[:2])) > geo.radius + 0.03


#: A block below a platform's top must be this far (m) from the platform's sides for the open hand
#: (8 cm between the fingers, plus the fingers) to reach down around it.
PLATFORM_CLEARANCE = 0.075


def _graspable_place(geo: TeamGeometry, p: F64) -> bool:
    """Not down beside a platform (in the gap between the static and goal platforms, or against one)."""
    for c in (geo.goal_xyz, geo.static_xyz):
        if float(p[2]) < float(c[2]) and float(np.max(np.abs(p[:2] - c[:2]))) < geo.platform_half + PLATFORM_CLEARANCE:
            return False
    return True


def _side_look(motion: Motion, det: Detections, geo: TeamGeometry, stack: StackModel
               ) -> tuple[dict[str, BlockView], F64] | None:
    """A look from the base side of the stack, higher than its top (sees its upper faces)."""
    xy = stack.top_xy()
    to_base = -xy / max(1e-9, float(np.linalg.norm(xy)))
    for back, up in ((0.12, 0.16), (0.16, 0.22), (0.08, 0.12), (0.2, 0.3)):
        res = look_at(motion, det, geo, xy, stack.top_z(), up, dx=float(to_base[0] * back), dy=float(to_base[1] * back))
        if res is not None:
            return res
    return _tilted_look(motion, det, geo, stack)


def _tilted_look(motion: Motion, det: Detections, geo: TeamGeometry, stack: StackModel
                 ) -> tuple[dict[str, BlockView], F64] | None:
    """The camera aimed at the centre of the top face along a tilted optical axis, from the base
    side and above: the view a stack too tall for a camera straight above it still allows (a hand
    tilted like the placing hand, 25-45 deg). First straight up to the look's height."""
    xy = stack.top_xy()
    point = np.array([xy[0], xy[1], stack.top_z()])
    out = math.atan2(float(xy[1]), float(xy[0]))
    for tilt in (0.61, 0.44, 0.8):
        R = hand_pose(0.0, 0.0, 0.0, out, tilt)[:3, :3]
        for d in (0.18, 0.14, 0.24, 0.10):
            p = point - d * R[:, 2] - R @ geo.camera_offset_tcp
            T = hand_pose(float(p[0]), float(p[1]), float(p[2]), out, tilt)
            try:
                q = motion.solve(T)
            except MotionFailed:
                continue
            T_now = motion.tcp()
            if float(T_now[2, 3]) < float(p[2]):
                up = T_now.copy()
                up[2, 3] = float(p[2])
                try:
                    motion.line(up, velocity_scale=0.5, max_speed=0.3, fallback_joint=False)
                except MotionFailed:
                    pass
            motion.joints(q)
            motion.counters.inc("stack_look_tilted")
            return look(det, frames=4), motion.tcp(q) @ geo.T_ee_camera
    return None


def rise_beside(motion: Motion, stack: StackModel, z: float, radius: float = 0.25) -> bool:
    """Straight up to TCP height ``z`` (m) when the hand is beside the stack (within ``radius`` m of
    its axis) and lower, so that the joint move to a look above the stack starts at the look's
    height: a 10-high stack was knocked over by the joint move from the retreat pose, level with its
    top, to the look pose above it (bench seed 3, the look right after the 10th placement). True if
    it rose."""
    T = motion.tcp()
    z0 = float(T[2, 3])
    if stack.count == 0 or float(np.linalg.norm(T[:2, 3] - stack.top_xy())) > radius or z0 >= z - 0.01:
        return False
    for zz in (z, 0.5 * (z + z0)):
        up = T.copy()
        up[2, 3] = zz
        try:
            motion.line(up, velocity_scale=0.8, max_speed=0.5, fallback_joint=False)
            motion.counters.inc("stack_look_rise")
            return True
        except MotionFailed:
            continue
    return False


def check_stack(motion: Motion, det: Detections, geo: TeamGeometry, stack: StackModel,
                corr: CameraCorrection, distance: float = 0.2) -> StackCheck:
    """Look at the stack and decide whether it stands (see the module doc); updates ``stack``
    (top pose when confirmed; only its standing part, and a free site when none, after a topple)."""
    believed = stack.count
    top = stack.top_z()
    xy = stack.top_xy()
    views: dict[str, tuple[F64, F64]] = {}
    d = reachable_camera_distance(motion, geo, xy, top, distance)
    if d is not None and top > TALL_STACK_Z:  # beside a low stack the joint move passes above it
        rise_beside(motion, stack, float(geo.tcp_for_camera_over(xy, top + d)[2, 3]))
    first = look_at(motion, det, geo, xy, top, d) if d is not None else _tilted_look(motion, det, geo, stack)
    views.update(corrected(first, corr))
    sight = _read(views, stack, geo)
    names = {b.name for b in stack.blocks}
    if sight.standing < believed and not names & set(sight.off_stack):
        # no block of the stack seen lying elsewhere: look again from the base side before deciding
        # (a wrong "toppled" would bring the next block in below the real top)
        views.update(corrected(_side_look(motion, det, geo, stack), corr))
        sight = _read(views, stack, geo)
    moved = sorted(names & set(sight.off_stack))  # blocks believed on the stack, seen lying off it
    t = motion.now()
    fallen_t = [StaticTarget(n, p, yaw, t) for n, (p, yaw) in sight.off_stack.items()
                if _near_goal(geo, p) and _graspable_place(geo, p)]
    if sight.standing == believed and sight.top is not None and sight.top_p is not None:
        stack.on_measured_top(sight.top_p[:2], sight.top_yaw)
        motion.counters.inc("stack_confirmed")
        return StackCheck("confirmed", believed, believed, sight.top, f"{sight.top} on top at level {sight.standing}", t,
                          fallen_t)
    if sight.standing > believed and sight.top is not None and sight.top_p is not None:
        # more on the stack than the model holds (a block left there by a failed step): adopt them
        for k in range(believed, sight.standing):
            name = sight.top if k == sight.standing - 1 else f"level{k + 1}?"
            stack.blocks.append(PlacedBlock(name, kind_of(name), sight.top_p[:2].copy(),
                                            stack.goal_top_z + (k + 1) * geo.edge, sight.top_yaw or 0.0))
        motion.counters.inc("stack_grown")
        return StackCheck("grown", believed, sight.standing, sight.top,
                          f"{sight.standing} standing, {believed} believed: model follows the camera", t, fallen_t)
    if sight.standing < believed and (sight.standing > 0 or moved):
        motion.counters.inc("stack_toppled")
        why = (f"stack toppled: {believed} believed, {sight.standing} standing "
               f"(top {sight.top or 'none'} on the axis; {', '.join(moved) or 'no stack block'} seen lying off it)")
        _log.warning("stack toppled", extra=kv(believed=believed, standing=sight.standing, top=sight.top,
                                               fallen=[f.name for f in fallen_t], t=round(t, 2)))
        stack.reset_to(sight.standing)
        if sight.standing and sight.top_p is not None:
            stack.on_measured_top(sight.top_p[:2], sight.top_yaw)
        else:
            stack.site = free_site(geo, stack.site, [f.p for f in fallen_t])
        return StackCheck("toppled", believed, sight.standing, sight.top, why, t, fallen_t)
    motion.counters.inc("stack_unseen")
    return StackCheck("unseen", believed, believed, None, f"stack top not seen ({sight.seen} block(s) in view)", t,
                      fallen_t)


def _read(views: dict[str, tuple[F64, F64]], stack: StackModel, geo: TeamGeometry) -> StackSighting:
    """The sighting about the believed top (or the site, if the top leans away from it)."""
    a = stack_from_views(views, stack.top_xy(), stack.goal_top_z, geo.edge)
    b = stack_from_views(views, stack.site[:2], stack.goal_top_z, geo.edge)
    return a if a.standing >= b.standing else b


def find_fallen(motion: Motion, det: Detections, geo: TeamGeometry, stack: StackModel, corr: CameraCorrection,
                exclude: set[str]) -> list[StaticTarget]:
    """Blocks lying flat around the goal platform, off the stack, whose grasp the arm reaches; nearest
    to the stack first. Looks from high above the goal platform and above the table beside it."""
    views: dict[str, tuple[F64, F64]] = {}
    g = geo.goal_xyz
    for dx, dy, z, dist in ((0.0, 0.0, float(g[2]), 0.38), (-0.12, 0.0, geo.table_z, 0.5)):
        views.update(corrected(look_at(motion, det, geo, g[:2], z, dist, dx=dx, dy=dy), corr))
    sight = _read(views, stack, geo)
    t = motion.now()
    out = []
    for name, (p, yaw) in sight.off_stack.items():
        if name in exclude or not _near_goal(geo, p) or not _graspable_place(geo, p):
            continue
        try:
            motion.solve(hand_pose(float(p[0]), float(p[1]), float(p[2]) + 0.1, yaw))
            motion.solve(hand_pose(float(p[0]), float(p[1]), float(p[2]), yaw))
        except MotionFailed:
            continue
        out.append(StaticTarget(name, p, yaw, t))
    out.sort(key=lambda s: float(np.linalg.norm(s.p[:2] - stack.site[:2])))
    _log.info("fallen blocks", extra=kv(views=sorted(views), lying=sorted(sight.off_stack), reachable=[s.name for s in out]))
    return out


def free_site(geo: TeamGeometry, site: F64, blocked: list[F64], clear_m: float = 0.07) -> F64:
    """A stack site on the goal platform at least ``clear_m`` from every block in ``blocked``: the
    present site if it is free, else the nearest of a grid over the platform top (inside by 4 cm)."""
    def free(xy: F64) -> bool:
        return all(float(np.linalg.norm(np.asarray(b, float)[:2] - xy)) >= clear_m for b in blocked)
    if free(site[:2]):
        return site
    g = geo.goal_xyz
    m = geo.platform_half - 0.04
    grid = [np.array([g[0] + i * m / 2, g[1] + j * m / 2]) for i in range(-2, 3) for j in range(-2, 3)]
    grid.sort(key=lambda xy: float(np.linalg.norm(xy - site[:2])))
    for xy in grid:
        if free(xy):
            return np.array([xy[0], xy[1], site[2]])
    return site


def rebuild_scores_more(fallen: StaticTarget, turntable_left: int) -> bool:
    """Whether picking ``fallen`` next scores more per second than the next turntable block (see the
    module doc): both would go on the same level, so the value and the time decide."""
    value = 20.0 if kind_of(fallen.name) == "dynamic" else 10.0
    fallen_rate = value / FALLEN_PICK_S
    turntable_rate = 20.0 / INTERCEPT_S if turntable_left > 0 else 0.0
    return fallen_rate >= turntable_rate or math.isclose(fallen_rate, turntable_rate)
