"""Predictive turntable policy (ours): intercept the next reachable block in sync with the disk.

1. **Observe** the reachable arc from a fixed pose (camera ~0.3 m above the arc): the tracker's
   angular velocity and centre, and corrected sightings of every visible block
   (:class:`~.turntable.TurntableModel`). Omega is measured, never assumed.
2. **Choose** the block that can be in the hand soonest (all dynamic blocks are worth the same, so
   the earliest interception maximises points per second): for each tracked block, the window
   of descent starts after the arm can get there at which the whole tracking path (hover,
   descent, close, lift) stays inside the reach (local IK); a look two interceptions ahead takes
   the block that leaves the reach first when the soonest one would lose it (see
   :func:`choose_target`); perception's ``predict`` answers for the chosen block as a cross-check.
3. **Hover** above where the block will be when the descent starts and wait, looking: the camera
   (5 cm off the TCP) sees the block arrive, giving a fresh sighting from a short distance.
   Frames without the block abandon the interception (the block is not where predicted); no frame
   at all (frame latency, a dropped frame) says nothing about it, and the descent goes on the
   arc look's sighting when that is at most ``BLIND_MAX_AGE_S`` old (counter ``intercept_blind``).
4. **Descend in sync**: one time-parameterised joint path (DLS through the predicted TCP poses
   every 20 ms) that follows the block's predicted position and yaw while descending, holds while
   the fingers close (width-checked grasp), then lifts. The in-hand offset is the predicted block
   position minus the TCP at the closing time (zero along the closing axis).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from pickbus.geometry import wrap_grasp_yaw
from pickbus.client import Detections
from pickbus.log import kv
from pickbus.kin.poses import top_down_pose

from .calibration import CameraCorrection
from .geometry import F64, TeamGeometry, hand_pose
from .motion import Motion, MotionFailed
from .observe import collect, fuse, look_frames, predict, track
from .stacking import HeldBlock, tcp_yaw
from .static import GRASP_ABOVE_CENTRE
from .turntable import TurntableModel

__all__ = ["Intercept", "Window", "observe_turntable", "choose_target", "reach_window", "intercept", "observation_pose",
           "hover_verdict", "BLIND_MAX_AGE_S"]

_log = logging.getLogger("pickbus.strategy.predictive")

#: Timeline of an interception after the descent starts (s): descent, close, lift start, end.
T_DESCEND, T_CLOSE, T_LIFT, T_END = 1.0, 1.1, 1.65, 2.3
CAMERA_DISTANCE = 0.17  #: m from the camera to the block top at the hover pose
LIFT = 0.12       #: m lifted after the grasp
#: s: with no frame at all in the hover look, descend on a sighting at most this old (bus s)
BLIND_MAX_AGE_S = 6.0


@dataclass(frozen=True)
class Intercept:
    """A planned interception: block, descent start time (bus s), grasp yaw branch offset."""

    name: str
    t_descend: float
    yaw_branch: float
    p_at_descend: F64
    tilt: float = 0.0


def observation_pose(geo: TeamGeometry, distance: float = 0.30) -> F64:
    """TCP pose with the camera ``distance`` above the disk surface over the reachable arc, the
    camera's long image axis along the arc (base x), the camera on the far side of the TCP."""
    mid = geo.turntable_point(0.24, geo.nearest_angle, float(geo.turntable_xyz[2]))
    # blocks arrive from +x for the blue side (disk at -y), from -x for red: look a little upstream
    up = 0.05 * (1.0 if geo.side < 0 else -1.0)
    return geo.tcp_for_camera_over(mid[:2] + [up, 0.0], float(mid[2]) + geo.edge + distance,
                                   geo.side * math.pi / 2)


def observe_turntable(motion: Motion, perceiver: Detections, geo: TeamGeometry, corr: CameraCorrection,
                      model: TurntableModel, dur_s: float = 1.0) -> int:
    """Look at the arc for ``dur_s`` (bus s); updates ``model``; returns the blocks seen."""
    T = observation_pose(geo)
    q = motion.solve(T)
    motion.joints(q)
    T_bc = motion.tcp(q) @ geo.T_ee_camera
    frames = collect(perceiver, frames=max(3, int(dur_s * 25)), timeout_s=dur_s, settle_s=0.1)
    surface_z = float(geo.turntable_xyz[2])
    model.add_frames(frames, corr, T_bc, surface_z, geo.edge)
    rejected = model.rejected_tracks
    model.update_track(perceiver, corr, T_bc, motion.now())
    if model.rejected_tracks > rejected:
        motion.counters.inc("omega_track_rejected")
        _log.warning("tracker omega disagrees with the own looks: own looks' omega taken",
                     extra=kv(omega=model.omega, omega_std=model.omega_std, track_omega=_track_omega(perceiver)))
    n = model.add_views(fuse(frames), corr, T_bc, surface_z, geo.edge)
    model.t_look = motion.now()
    motion.counters.inc("turntable_looks")
    return n


def _track_omega(perceiver: Detections) -> float | None:
    tr = track(perceiver)
    return None if tr is None else round(float(tr.omega_rad_s), 5)


def _yaw_near(yaw: float, ref: float) -> float:
    """The equivalent (mod 90 deg) of ``yaw`` closest to ``ref``."""
    return ref + wrap_grasp_yaw(yaw - ref)


def _grasp_z(model: TurntableModel, name: str) -> float:
    return float(model.blocks[name].p[2]) + GRASP_ABOVE_CENTRE


def hover_pose(geo: TeamGeometry, p: F64, yaw: float, distance: float = CAMERA_DISTANCE) -> F64:
    """TCP pose with the camera ``distance`` above the top of a block centred at ``p``, at ``yaw``."""
    return geo.tcp_for_camera_over(p[:2], float(p[2]) + 0.5 * geo.edge + distance, yaw)


def _path_poses(model: TurntableModel, name: str, t_d: float, yaw_ref: float, T_start: F64, dt: float = 0.02,
                tilt: float = 0.0) -> tuple[list[float], list[F64]] | None:
    """Absolute times and TCP poses of the tracking path that starts its descent at ``t_d`` from the
    hover pose ``T_start``: the hover offset fades out while descending (min-jerk), then the TCP
    follows the block, holds while closing, and lifts straight up."""
    z_g = _grasp_z(model, name)
    pr0 = model.predict(name, t_d)
    if pr0 is None:
        return None
    off0 = T_start[:2, 3] - pr0[0][:2]
    z_h = float(T_start[2, 3])
    times, poses = [], []
    n = int(math.ceil(T_END / dt))
    lift_xy: F64 | None = None
    lift_yaw = 0.0
    for i in range(n + 1):
        tau = i * dt
        t = t_d + tau
        pr = model.predict(name, min(t, t_d + T_LIFT))
        if pr is None:
            return None
        p, yaw = pr
        yaw = _yaw_near(yaw, yaw_ref)
        xy = p[:2].copy()
        a = tilt
        if tau <= T_DESCEND:
            s = _mj(tau / T_DESCEND)
            z = z_h + (z_g - z_h) * s
            xy += (1.0 - s) * off0
            a = tilt * s
        elif tau <= T_LIFT:
            z = z_g
        else:
            z = z_g + LIFT * _mj((tau - T_LIFT) / (T_END - T_LIFT))
        if tau >= T_LIFT:
            if lift_xy is None:
                lift_xy, lift_yaw = xy.copy(), yaw
            xy, yaw = lift_xy, lift_yaw
        times.append(t)
        poses.append(hand_pose(float(xy[0]), float(xy[1]), float(z), float(yaw), a))
    return times, poses


def _mj(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return 10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5


def _reachable(motion: Motion, geo: TeamGeometry, model: TurntableModel, name: str, t_d: float, yaw_ref: float,
               tilt: float = 0.0) -> bool:
    z_g = _grasp_z(model, name)
    for tau, dz in ((0.0, None), (T_CLOSE, 0.0), (T_LIFT, 0.0), (T_END, LIFT)):
        pr = model.predict(name, t_d + min(tau, T_LIFT))
        if pr is None:
            return False
        p, yaw = pr
        yaw = _yaw_near(yaw, yaw_ref)
        T = hover_pose(geo, p, yaw) if dz is None else hand_pose(float(p[0]), float(p[1]), z_g + dz, yaw, tilt)
        try:
            motion.solve(T)
        except MotionFailed:
            return False
    return True


def _yaw_ref(motion: Motion, model: TurntableModel, name: str, t: float, tilt: float = 0.0) -> float:
    """Grasp-yaw branch (mod 90 deg): the most central canonical wrist angle; with a tilt, the
    branch whose finger axis (TCP x) points most nearly away from the base (the wrist leans in)."""
    pr = model.predict(name, t)
    assert pr is not None
    p, yaw = pr
    q1 = math.atan2(float(p[1]), float(p[0]))
    best, best_cost = yaw, math.inf
    for k in range(-4, 5):
        y = yaw + k * math.pi / 2
        q7 = math.pi / 4 + q1 - y
        if abs(q7) >= 2.6:
            continue
        cost = abs(((y - q1) + math.pi) % (2 * math.pi) - math.pi) if tilt else abs(q7 - 0.3)
        if cost < best_cost:
            best, best_cost = y, cost
    return best


@dataclass(frozen=True)
class Window:
    """When one block can be intercepted: the first and the last descent start (bus s) from which
    the whole tracking path stays in reach, seen from ``t_ready``."""

    name: str
    t_start: float
    t_exit: float
    yaw_branch: float
    p_at_start: F64


def reach_window(motion: Motion, geo: TeamGeometry, model: TurntableModel, name: str, t_ready: float,
                 t_stop: float, step_s: float = 0.25, tilt: float = 0.0) -> Window | None:
    """The block's interception window starting at or after ``t_ready`` and before ``t_stop``
    (bus s), or None. The exit is where the arc leaves the reach, backed off until the path
    (from that descent start) is reachable; the exit is an estimate (IK at a few points)."""
    r = model.radius(name)
    if r < 0.195 or r > geo.radius:
        return None
    t = t_ready
    while t < t_stop:
        if geo.in_reach_angle(model.angle(name, t), r):
            yref = _yaw_ref(motion, model, name, t, tilt)
            if _reachable(motion, geo, model, name, t, yref, tilt):
                pr = model.predict(name, t)
                if pr is None:
                    return None
                te = t
                while te - t < 60.0 and geo.in_reach_angle(model.angle(name, te + step_s + T_LIFT), r):
                    te += step_s
                while te > t and not _reachable(motion, geo, model, name, te,
                                                _yaw_ref(motion, model, name, te, tilt), tilt):
                    te -= 4 * step_s
                return Window(name, t, max(t, te), yref, pr[0])
        t += step_s
    return None


def choose_target(motion: Motion, geo: TeamGeometry, model: TurntableModel, t_ready: float,
                  horizon_s: float = 30.0, step_s: float = 0.25, tilt: float = 0.0,
                  cycle_s: float | None = None, t_last: float | None = None) -> Intercept | None:
    """The interception to start next (at or after ``t_ready``, bus s), or None.

    Greedy (the soonest start) unless a look two interceptions ahead says otherwise: with
    ``cycle_s`` (s from one descent start to the earliest next one: place, look, leave, travel),
    of every ordered pair of windows (A then B, B no earlier than A's start + ``cycle_s`` and
    inside its window, and no later than ``t_last``) the one whose second start is soonest gives
    the first. This is earliest-deadline-first for blocks close together on the disk: two blocks
    a few seconds apart are both taken when the one that leaves the reach first goes first,
    instead of the second going round the disk again (a full turn is ~110 s)."""
    if model.omega is None:
        return None
    wins = [w for name in list(model.blocks)
            if (w := reach_window(motion, geo, model, name, t_ready, t_ready + horizon_s, step_s, tilt)) is not None]
    if not wins:
        return None
    first = min(wins, key=lambda w: w.t_start)
    if cycle_s is not None and len(wins) > 1:
        best: tuple[float, float, Window] | None = None
        for a in wins:
            if t_last is not None and a.t_start > t_last:
                continue
            for b in wins:
                if b is a:
                    continue
                s_b = max(b.t_start, a.t_start + cycle_s)
                if s_b > b.t_exit or (t_last is not None and s_b > t_last):
                    continue
                key = (s_b, a.t_start, a)
                if best is None or key[:2] < best[:2]:
                    best = key
        if best is not None and best[2] is not first:
            motion.counters.inc("choose_lookahead")
            _log.info("interception order from the look ahead",
                      extra=kv(first=best[2].name, greedy=first.name, cycle_s=round(cycle_s, 2),
                               windows={w.name: [round(w.t_start, 2), round(w.t_exit, 2)] for w in wins}))
            first = best[2]
    return Intercept(first.name, first.t_start, first.yaw_branch, first.p_at_start, tilt)


def hover_verdict(seen: bool, n_frames: int, in_views: bool, age_s: float) -> str:
    """What the look from the hover pose says about the interception (step 3 of the module doc).

    seen: the look refreshed the target's sighting in the model. n_frames: frames the look got.
    in_views: the target was among the detections (even if the model did not take the view).
    age_s: s since the sighting the plan was made on (bus clock).
    Returns ``"seen"``, ``"unconfirmed"`` (detected, not taken: descend on the model),
    ``"blind"`` (no frame at all, a sighting at most :data:`BLIND_MAX_AGE_S` old: descend on the
    model) or ``"gone"`` (frames without the target, or no frame and an old sighting: abandon)."""
    if seen:
        return "seen"
    if not n_frames and age_s < BLIND_MAX_AGE_S:
        return "blind"
    return "unconfirmed" if in_views else "gone"


def intercept(motion: Motion, perceiver: Detections, geo: TeamGeometry, corr: CameraCorrection,
              model: TurntableModel, plan: Intercept, *, lead_s: float = 0.6) -> tuple[HeldBlock | None, str]:
    """Hover, refresh, descend in sync, grasp, lift (see the module doc). (held, "") or (None, why)."""
    e = geo.edge
    name = plan.name
    pr0 = model.predict(name, plan.t_descend)
    if pr0 is None:
        return None, "target unknown"
    p0, yaw0 = pr0
    T_h = hover_pose(geo, p0, _yaw_near(yaw0, plan.yaw_branch))
    q_h = motion.solve(T_h)
    motion.open()
    motion.joints(q_h)
    now = motion.now()
    if now > plan.t_descend - 0.15:
        motion.counters.inc("intercept_late")
        return None, f"arrived {now - plan.t_descend + 0.15:.2f} s late at the hover pose"
    # wait at the hover pose, looking; keep the freshest sighting of the target
    T_bc = motion.tcp(q_h) @ geo.T_ee_camera
    motion.sleep_until(plan.t_descend - lead_s, wall_timeout_s=60.0)
    n_frames, views = look_frames(perceiver, settle_s=0.05, frames=6,
                                  timeout_s=max(0.05, min(lead_s - 0.35, plan.t_descend - 0.25 - motion.now())))
    age_s = motion.now() - model.blocks[name].t_s  # of the sighting the plan was made on
    seen = model.add_views({k: v for k, v in views.items() if k == name}, corr, T_bc,
                           float(geo.turntable_xyz[2]), e)
    verdict = hover_verdict(seen > 0, n_frames, name in views, age_s)
    if verdict == "blind":
        # no frame in the window (frame latency, a dropped frame): that says nothing about the
        # block; the model's sighting is fresh enough to descend on (realism typical, seed 6: the
        # interception was abandoned for this and the next 40 s of the match had no target)
        motion.counters.inc("intercept_blind")
        _log.info("no frame at the hover pose: descending on the model",
                  extra=kv(block=name, sighting_age_s=round(age_s, 2)))
    elif verdict != "seen":
        motion.counters.inc("intercept_not_seen")
        if verdict == "gone":
            model.missed(name)  # taken by the other team, knocked over, or not where predicted
            return None, "target not seen from the hover pose"
    cross = predict(perceiver, name, plan.t_descend)
    if cross is not None:
        mine = model.predict(name, plan.t_descend)
        if mine is not None:
            d = float(np.linalg.norm(corr.correct(cross.T_base_block[:3, 3], T_bc)[:2] - mine[0][:2]))
            motion.counters.inc("predict_checked")
            if d > 0.02:
                motion.counters.inc("predict_disagrees")
    path = _path_poses(model, name, plan.t_descend, plan.yaw_branch, motion.tcp(q_h), tilt=plan.tilt)
    if path is None:
        return None, "target lost from the model"
    times, poses = path
    q_now = motion.q()
    try:
        qs = motion.path_through(q_now, poses)[1:]
    except MotionFailed as exc:
        return None, f"tracking path: {exc}"
    t_send = motion.now()
    if times[0] - t_send < 0.05:
        motion.counters.inc("intercept_late")
        return None, "no time left to send the tracking path"
    cid = motion.follow([t - t_send for t in times], qs, wait=False)
    motion.sleep_until(plan.t_descend + T_CLOSE, wall_timeout_s=30.0)
    T_close = motion.tcp()
    pr = model.predict(name, motion.now())
    ok = motion.grasp(e, force=40.0)
    motion.wait_motion(cid, T_END + 2.0)
    if not ok or not motion.holding():
        motion.counters.inc("dynamic_grasp_failed")
        w = motion.width()
        motion.open()
        return None, f"grasp missed (width {w:.4f} m)"
    nominal = T_close[:3, :3].T @ np.array([0.0, 0.0, -GRASP_ABOVE_CENTRE])
    off = nominal.copy()
    if pr is not None:
        d_base = pr[0] - T_close[:3, 3]
        off = T_close[:3, :3].T @ d_base
        off[1] = 0.0  # the fingers centred it along the closing axis
        if float(np.linalg.norm(off - nominal)) > 0.02:
            off = nominal
    motion.counters.inc("dynamic_grasp_ok")
    _log.info("dynamic block grasped", extra=kv(block=name, in_hand_x_mm=round(float(off[0]) * 1000, 1),
                                                 yaw_deg=round(math.degrees(tcp_yaw(T_close)), 1)))
    model.forget(name)
    return HeldBlock(name, "dynamic", off, centred=True, z_known=corr.calibrated, tilt=plan.tilt), ""
