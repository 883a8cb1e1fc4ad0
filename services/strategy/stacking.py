"""The stack on the goal platform: its model (where, how high, measured) and the place routine.

Placing (report section 2.4, made closed-loop):

1. Target x, y: the top block's measured position, nudged back toward the stack axis (at most a
   few mm per block, so a lean is corrected without a ledge); the held block's in-hand offset is
   compensated, and the wrist yaw is chosen so the held block's faces line up with the top block's.
2. Approach above the target (from above while the hand reaches, otherwise sideways from the
   base side at the height of the stack top), then a **guarded descent**: slow straight line that
   stops when the vertical TCP force changes (the held block touched the stack top). The contact
   height measures the real stack top (no platform-height constant is trusted).
3. Release gently (fingers open just past the block at low speed), lift straight up, open fully.
4. The stack is then confirmed from the camera (:func:`.rebuild.check_stack`).

:func:`recentre` is the report's stack-lean lesson: a block held off-centre is set down on a free
spot and re-grasped with the wrist turned 90 deg, which centres it along both finger axes.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from pickbus import faults
from pickbus.client import Detections
from pickbus.log import kv
from pickbus.geometry import wrap_grasp_yaw

from .geometry import FINGERTIP_BELOW_TCP, F64, TeamGeometry, hand_pose
from .motion import GuardResult, Motion, MotionFailed, lag_threshold
from .observe import BlockView, look

__all__ = ["HeldBlock", "PlacedBlock", "StackModel", "PlaceResult", "place_block", "place_tilt", "recentre",
           "tcp_yaw", "look_at", "reachable_camera_distance", "retreat_from_top", "fingertip_low_z", "pad_plane_dir"]

_log = logging.getLogger("pickbus.strategy.stacking")

#: Fault point: a toppled stack on purpose, to rehearse the stack check and the rebuild.
KNOCK_TOP = faults.point("strategy.knock_top", "at the next release on a stack of 2 or more, the open hand sweeps "
                         "along its closing axis through the block it just released, which falls off the stack")


def tcp_yaw(T: F64) -> float:
    """Yaw (rad) of a top-down TCP pose: heading of its x axis."""
    return math.atan2(float(T[1, 0]), float(T[0, 0]))


@dataclass
class HeldBlock:
    """The block in the hand: name, kind, and its centre in the TCP frame (m; z along the TCP z
    axis, i.e. positive below the TCP). ``centred`` when both x and y are known to be ~0."""

    name: str
    kind: str
    offset_tcp: F64 = field(default_factory=lambda: np.zeros(3))
    centred: bool = False
    z_known: bool = False
    tilt: float = 0.0  #: hand tilt about the TCP y axis at which the block is upright (rad)


@dataclass(frozen=True)
class PlacedBlock:
    name: str
    kind: str
    xy: F64            #: measured (or commanded) centre, base frame
    top_z: float       #: top face height, m
    yaw: float         #: grasp-equivalent yaw of its faces (mod 90 deg)


@dataclass
class StackModel:
    """What the strategy believes about its stack (base frame, m)."""

    site: F64                      #: axis of the stack (x, y) where it is built
    goal_top_z: float              #: goal platform top (nominal until measured)
    goal_measured: bool = False
    blocks: list[PlacedBlock] = field(default_factory=list)
    max_step_m: float = 0.004      #: largest deliberate offset of a block on the one below
    full: bool = False             #: no further block can be placed (reach)

    @property
    def count(self) -> int:
        return len(self.blocks)

    def top_z(self) -> float:
        """Height of the surface the next block rests on."""
        return self.blocks[-1].top_z if self.blocks else self.goal_top_z

    def top_xy(self) -> F64:
        return self.blocks[-1].xy.copy() if self.blocks else self.site[:2].copy()

    def top_yaw(self) -> float | None:
        return self.blocks[-1].yaw if self.blocks else None

    def target_xy(self) -> F64:
        """Where the next block's centre goes: on the top block, nudged toward the axis."""
        top = self.top_xy()
        d = self.site[:2] - top
        n = float(np.linalg.norm(d))
        if n > self.max_step_m:
            d = d * (self.max_step_m / n)
        return top + d

    def on_measured_top(self, xy: F64, yaw: float | None) -> None:
        """Replace the top block's position (and yaw) by a measurement."""
        if not self.blocks:
            return
        b = self.blocks[-1]
        self.blocks[-1] = PlacedBlock(b.name, b.kind, np.asarray(xy, float)[:2].copy(), b.top_z,
                                      b.yaw if yaw is None else yaw)

    def reset_to(self, n: int) -> None:
        """Keep only the lowest ``n`` blocks (after a fall)."""
        del self.blocks[max(0, n):]


@dataclass(frozen=True)
class PlaceResult:
    ok: bool
    why: str
    contact: bool
    surface_z: float


def look_at(motion: Motion, perceiver: Detections, geo: TeamGeometry, xy: F64, top_z: float,
            distance: float, dx: float = 0.0, dy: float = 0.0, frames: int = 4) -> tuple[dict[str, BlockView], F64] | None:
    """Move the camera ``distance`` above the point (xy + (dx, dy), top_z), yaw 0, and look.

    Returns (views by block name, T_base_camera) or None if the pose is out of reach."""
    T = geo.tcp_for_camera_over(np.asarray(xy, float)[:2] + [dx, dy], top_z + distance)
    try:
        q = motion.solve(T)
    except MotionFailed:
        return None
    motion.joints(q)
    views = look(perceiver, frames=frames)
    return views, motion.tcp(q) @ geo.T_ee_camera


def reachable_camera_distance(motion: Motion, geo: TeamGeometry, xy: F64, top_z: float,
                               wanted: float, least: float = 0.09) -> float | None:
    d = wanted
    while d >= least - 1e-9:
        T = geo.tcp_for_camera_over(xy, top_z + d)
        try:
            motion.solve(T)
            return d
        except MotionFailed:
            d -= 0.02
    return None


def _place_yaw_candidates(current: float, top_yaw: float | None, site_xy: F64, radial_first: bool) -> list[float]:
    """The four wrist yaws that line the held block's faces up with the top block's (mod 90 deg),
    nearest to the current yaw first; with ``radial_first`` the two whose finger axis (TCP x)
    points along the line to the base come first (the way out when the arm cannot lift)."""
    base = current if top_yaw is None else top_yaw + wrap_grasp_yaw(current - top_yaw)
    out = []
    for k in (0, 1, -1, 2):
        y = base + k * math.pi / 2
        out.append((y + math.pi) % (2 * math.pi) - math.pi)
    if radial_first:
        radial = math.atan2(float(site_xy[1]), float(site_xy[0]))
        out.sort(key=lambda y: -abs(math.cos(y - radial)))
    return out


#: Hand tilts tried (rad) when a top-down hand cannot reach above the stack: 0, 15, 25, 35 deg.
TILTS = (0.0, 0.26, 0.44, 0.61)


def place_tilt(motion: Motion, geo: TeamGeometry, stack: StackModel) -> float | None:
    """Hand tilt (rad) the next block needs to be set on the stack: 0 while a top-down hand reaches
    (with the approach clearance, above the stack and at the waypoint nearer the base), else the
    least of TILTS that does; None if none does."""
    xy = stack.target_xy()
    z = stack.top_z() + 0.5 * geo.edge + 0.004 + 0.02
    out = math.atan2(float(xy[1]), float(xy[0]))
    for tilt in TILTS:
        try:
            motion.solve(hand_pose(float(xy[0]), float(xy[1]), z, out if tilt else 0.0, tilt))
            motion.solve(hand_pose(float(xy[0]) - SIDE_OFFSET, float(xy[1]), z, out if tilt else 0.0, tilt))
            return tilt
        except MotionFailed:
            continue
    return None


#: Above this stack-top height (m) the held block is brought in from a waypoint nearer the base.
TALL_STACK_Z = 0.40
#: How far toward the base that waypoint is (m).
SIDE_OFFSET = 0.14


#: Fault point: a wrong belief of where the block sits in the hand, as after an interception
#: planned on a wrong turntable speed (issue 28): the held block hangs lower than believed.
HELD_LOW = faults.point("strategy.held_low", "the next placement believes the held block 3 cm higher in the hand than "
                        "it is (kept for the block's later placements): the approach to the stack top is blocked")

#: Clearance (m) above the believed contact height at which a guarded approach ends its faster leg.
GUARDED_CLEARANCE = 0.05
#: m/s of the faster leg of a guarded approach (hover -> clearance), stopping on contact.
GUARDED_APPROACH_SPEED = 0.08


def place_block(motion: Motion, geo: TeamGeometry, stack: StackModel, held: HeldBlock, *,
                clearance: float | None = None, guard_speed: float = 0.03, hover: float = 0.08,
                guarded_approach: bool = False) -> PlaceResult:
    """Put the held block on the stack (see the module doc); updates ``stack`` on success.

    ``guarded_approach`` (the escalation after two failed placements, :mod:`.failures`): the in-hand
    height is not trusted: the approach ends GUARDED_CLEARANCE above the believed contact instead of
    1.5-3 cm, and its last leg down from the hover pose is itself a guarded line (a contact there is
    the placement's contact), so a block that hangs lower than believed lands instead of pressing
    the stack top until the motion times out."""
    if HELD_LOW.fire():
        held.offset_tcp = held.offset_tcp - np.array([0.0, 0.0, 0.03])
        _log.warning("fault point strategy.held_low: the held block is believed 3 cm higher in the hand",
                     extra=kv(block=held.name))
    e = geo.edge
    target = stack.target_xy()
    surface = stack.top_z()
    T_now = motion.tcp()
    tall = surface > TALL_STACK_Z
    tilt = held.tilt
    if tilt:  # a tilted hand: the finger axis must point away from the base for the lean to help
        out = math.atan2(float(target[1]), float(target[0]))
        yaws = [out, out + math.pi / 2, out - math.pi / 2]
    else:
        yaws = _place_yaw_candidates(tcp_yaw(T_now), stack.top_yaw(), target, tall)
    o = held.offset_tcp
    if clearance is None:  # a measured stack and a known in-hand height need less margin
        clearance = 0.015 if (stack.goal_measured and held.z_known) else 0.03
    if guarded_approach:
        clearance = max(clearance, GUARDED_CLEARANCE)
    centre = np.array([target[0], target[1], surface + 0.5 * e])
    q_pre = None
    yaw = yaws[0]
    tcp_xy = target
    z_contact = 0.0

    def tcp_for(y: float) -> tuple[F64, float]:
        R = hand_pose(0.0, 0.0, 0.0, y, tilt)[:3, :3]
        p = centre - R @ o  # TCP such that the block centre is at ``centre``
        return p[:2], float(p[2])

    for y in yaws:
        xy, zc = tcp_for(y)
        try:
            q_pre = motion.solve(hand_pose(float(xy[0]), float(xy[1]), zc + clearance, y, tilt))
            yaw, tcp_xy, z_contact = y, xy, zc
            break
        except MotionFailed:
            continue
    if q_pre is None:
        motion.counters.inc("place_unreachable")
        return PlaceResult(False, "unreachable", False, surface)
    z_pre = z_contact + clearance

    def at(z: float, dx: float = 0.0) -> F64:
        return hand_pose(float(tcp_xy[0]) + dx, float(tcp_xy[1]), z, yaw, tilt)

    # first rise where we are until the held block clears the stack top (no sideways sweep below it)
    T_here = motion.tcp()
    z_clear = surface + 0.5 * e + float(o[2]) + 0.05
    if float(T_here[2, 3]) < z_clear and float(np.linalg.norm(T_here[:2, 3] - target)) > 0.08:
        T_rise = T_here.copy()
        T_rise[2, 3] = z_clear
        try:
            motion.line(T_rise, velocity_scale=0.8, max_speed=0.5, fallback_joint=False)
        except MotionFailed:
            motion.counters.inc("place_rise_unreachable")
    T_pre = at(z_pre)
    T_hover = at(z_pre + hover)
    try:
        q_hover: F64 | None = motion.solve(T_hover, q_pre)
    except MotionFailed:
        q_hover = None
    def down_to_pre() -> GuardResult | None:
        """The last leg down to T_pre: a plain line, or guarded (a contact on the way: returned)."""
        if not guarded_approach:
            motion.line(T_pre, velocity_scale=0.6)
            return None
        motion.counters.inc("place_guarded_approach")
        v = GUARDED_APPROACH_SPEED
        g0 = motion.guarded_line(T_pre, max_speed=v, lag_m=lag_threshold(v))
        return g0 if g0.contact else None

    g_pre: GuardResult | None = None
    if tall:
        # a tall stack: come in from a waypoint nearer the base, already above the stack top
        z_t = z_pre + (hover if q_hover is not None else 0.0)
        motion.pose(at(z_t, -SIDE_OFFSET), seed=q_pre)
        motion.counters.inc("place_via_waypoint")
        if q_hover is None:
            motion.counters.inc("place_side_approach")
            motion.line(T_pre, velocity_scale=0.4, max_speed=0.25, fallback_joint=False)
        else:
            motion.line(T_hover, velocity_scale=0.5, max_speed=0.3)
            g_pre = down_to_pre()
    elif q_hover is not None:
        motion.joints(q_hover)
        g_pre = down_to_pre()
    else:
        motion.counters.inc("place_unreachable")
        return PlaceResult(False, "unreachable", False, surface)
    # on a tall stack the arm is near the edge of its workspace, where the force estimate loses the
    # vertical: stop on tracking lag too (a 10th block was pressed down with 77 N before the force showed)
    g = g_pre or motion.guarded_line(at(z_contact - 0.015), max_speed=guard_speed, lag_m=lag_threshold(guard_speed))
    if not g.contact:
        # lower than expected: the stack is shorter (a fall?) - keep going down to the platform
        motion.counters.inc("place_no_contact")
        floor = z_contact - (surface - stack.goal_top_z) - 0.015
        # as slowly as the first: pressing a block into a stack that is there after all topples it
        v = guard_speed if tall else 0.08
        g = motion.guarded_line(at(floor), max_speed=v, lag_m=lag_threshold(v) if tall else 0.0)
        if not g.contact:
            return PlaceResult(False, "no_contact", False, surface)
    z_tcp = float(g.T_tcp[2, 3])
    surface_meas = surface + (z_tcp - z_contact)
    if guarded_approach and stack.goal_measured and 0.0 < z_tcp - z_contact < 0.5 * e:
        # the stack was confirmed by the camera and the in-hand height was the doubt: the block hung lower
        motion.counters.inc("place_inhand_low")
        _log.warning("the held block hung lower than believed", extra=kv(block=held.name,
                                                                       low_mm=round((z_tcp - z_contact) * 1e3, 1)))
        surface_meas = surface
    # gentle release: open just past the block, slowly; then get the fingers clear of it
    motion.open(min(0.08, e + 0.012), speed=0.04)
    if stack.count >= 2 and KNOCK_TOP.fire():
        _knock(motion, g.T_tcp, geo.goal_xyz[:2] - geo.static_xyz[:2])
    else:
        retreat_from_top(motion, g.T_tcp, e, block_top_z=surface_meas + e)
    n_expected = stack.count
    if stack.goal_measured:
        n_real = int(round((surface_meas - stack.goal_top_z) / e))
    else:
        n_real = n_expected
    if n_real < n_expected:
        motion.counters.inc("stack_shorter_than_expected")
        _log.warning("stack is shorter than believed", extra=kv(believed=n_expected, measured=n_real,
                                                                surface=round(surface_meas, 4)))
        stack.reset_to(max(0, n_real))
    if not stack.goal_measured and stack.count == 0:
        stack.goal_top_z = surface_meas
        stack.goal_measured = True
    block_xy = g.T_tcp[:2, 3] + (g.T_tcp[:3, :3] @ o)[:2]
    stack.blocks.append(PlacedBlock(held.name, held.kind, block_xy, surface_meas + e, wrap_grasp_yaw(yaw)))
    motion.counters.inc("placed")
    _log.info("block placed", extra=kv(block=held.name, n=stack.count, surface=round(surface_meas, 4),
                                        contact_dFz=round(g.dF_z, 2), contact_by=g.by,
                                        lag_mm=round(g.lag_m * 1e3, 2), x=round(float(block_xy[0]), 4),
                                        y=round(float(block_xy[1]), 4)))
    return PlaceResult(True, "placed", True, surface_meas)


def _knock(motion: Motion, T_release: F64, away: F64, clear: float = 0.12) -> None:
    """Fault point ``strategy.knock_top`` instead of the retreat: the toppling move on purpose, the
    horizontal move of ``clear`` m at the release height along the closing axis, the sign along
    ``away`` (2,) (from the static platform to the goal: the block falls on the goal platform or
    beyond, not between the platforms), so the far finger sweeps the released block off the stack."""
    y = T_release[:2, 1] / max(1e-9, float(np.linalg.norm(T_release[:2, 1])))
    if float(y @ np.asarray(away, float)) < 0:
        y = -y
    T = T_release.copy()
    T[:2, 3] += y * clear
    motion.open(0.08, speed=0.1)
    try:
        motion.line(T, velocity_scale=0.6, max_speed=0.3, fallback_joint=False)
    except MotionFailed as exc:
        _log.warning("knock move failed", extra=kv(error=str(exc)))
    _log.warning("fault point strategy.knock_top: swept the released block off the stack",
                 extra=kv(event="knocked", t=round(motion.now(), 3)))


def _toward_base(xy: F64) -> F64:
    """Unit (2,) vector in the base frame from ``xy`` (m) toward the robot base."""
    return -np.asarray(xy, float) / max(1e-9, float(np.linalg.norm(xy)))


def leave_stack(motion: Motion, stack: StackModel, radius: float = 0.13, above: float = 0.18) -> bool:
    """If the hand is close to the stack (within ``radius`` m of its axis and lower than ``above``
    m over its top), move it straight toward the base until it is ``radius`` away, at the same
    height, so the next joint move cannot sweep through the stack. True if it moved."""
    T = motion.tcp()
    d = T[:2, 3] - stack.top_xy()
    dist = float(np.linalg.norm(d))
    if dist >= radius or float(T[2, 3]) > stack.top_z() + above or stack.count == 0:
        return False
    p = T[:2, 3]
    to_base = _toward_base(p)
    T_out = T.copy()
    for step in (radius - dist + 0.02, 0.6 * (radius - dist + 0.02)):
        T_out[:2, 3] = p + to_base * step
        try:
            motion.line(T_out, velocity_scale=0.6, max_speed=0.3, fallback_joint=False)
            motion.counters.inc("left_stack")
            return True
        except MotionFailed:
            continue
    motion.counters.inc("leave_stack_failed")
    return False


#: Half length of a finger pad along the TCP x axis (m; Franka Hand pad 17 mm long, from the hand model).
PAD_HALF_X = 0.009
#: Fingertips must be this far (m) above the released block's top before the hand moves across it.
TIP_CLEARANCE = 0.01


def fingertip_low_z(T_tcp: F64) -> float:
    """Height (m, base z) of the lowest point of the finger pads of a hand at ``T_tcp``: the pad's
    lower corners are FINGERTIP_BELOW_TCP along the TCP z axis and +-PAD_HALF_X along its x axis
    (a tilted hand lowers one corner)."""
    R = np.asarray(T_tcp, float)[:3, :3]
    zs = [float((R @ np.array([sx * PAD_HALF_X, 0.0, FINGERTIP_BELOW_TCP]))[2]) for sx in (-1.0, 1.0)]
    return float(T_tcp[2, 3]) + min(zs)


def pad_plane_dir(T_tcp: F64, toward: F64) -> F64:
    """Horizontal unit (2,) direction inside the finger-pad planes (perpendicular to the closing
    axis, TCP y), the sign that points along ``toward`` (2,). A hand moving along it slides its open
    fingers past a block held between them; any other horizontal move sweeps a finger into it."""
    y = np.asarray(T_tcp, float)[:2, 1]
    y = y / max(1e-9, float(np.linalg.norm(y)))
    d = np.array([-y[1], y[0]])
    return d if float(d @ toward) >= 0 else -d


def retreat_from_top(motion: Motion, T_release: F64, edge: float, clear: float = 0.12,
                     block_top_z: float | None = None) -> str:
    """Get the open fingers off a block just released on the stack without touching it, and the hand
    clear of the stack. ``block_top_z``: the released block's top face (m; default: a block centred
    on the TCP at ``T_release``). Returns "up" | "out".

    1. Up as far as the arm reaches (7, 5.5, 4, 3, 2.2 cm), then open fully.
    2. If the lowest fingertip is not TIP_CLEARANCE above the block's top (a tall stack at the edge
       of the workspace lifts only ~3 cm: the pads still straddle the block), slide out along the
       pad planes (:func:`pad_plane_dir`) until the fingers are off the block's footprint ("out").
       A horizontal move at an angle to the pads sweeps the far finger into the block: a 10-high
       stack was dragged over by the 12 cm move toward the base after a 3 cm lift, with the
       closing axis 30 deg off the line to the base (tests/bus/test_tall_stack.py).
    3. Then a horizontal move of ``clear`` m toward the base before anything else moves."""
    top = float(T_release[2, 3]) + 0.5 * edge if block_top_z is None else float(block_top_z)
    for dz in (0.07, 0.055, 0.04, 0.03, 0.022):
        T_up = T_release.copy()
        T_up[2, 3] += dz
        try:
            motion.line(T_up, velocity_scale=0.4, max_speed=0.15, fallback_joint=False)
            break
        except MotionFailed:
            continue
    motion.open(0.08, speed=0.1)
    T = motion.tcp()
    to_base = _toward_base(T[:2, 3])
    how = "up"
    if fingertip_low_z(T) < top + TIP_CLEARANCE:
        how = "out"
        motion.counters.inc("retreat_sideways")
        d = pad_plane_dir(T, to_base)
        moved = False
        # off the footprint: the block's half diagonal + the pad + margin (both ways, toward the base first)
        for step in (edge + 0.04, -(edge + 0.04), edge + 0.02, -(edge + 0.02)):
            T_out = T.copy()
            T_out[:2, 3] += d * step
            try:
                motion.line(T_out, velocity_scale=0.4, max_speed=0.15, fallback_joint=False)
                T, moved = T_out, True
                break
            except MotionFailed:
                continue
        if not moved:
            motion.counters.inc("retreat_blocked")
            _log.warning("cannot slide the fingers off the released block: the hand stays above it")
            return how
    T_clear = T.copy()
    T_clear[:2, 3] += to_base * clear
    try:
        motion.line(T_clear, velocity_scale=0.5, max_speed=0.3, fallback_joint=False)
    except MotionFailed:
        motion.counters.inc("retreat_not_clear")
    return how


def set_down(motion: Motion, geo: TeamGeometry, held: HeldBlock, spot: F64) -> float | None:
    """Put the held block down at ``spot`` (x, y, nominal surface z) with a guarded descent,
    release it and lift clear. Returns the measured surface height, or None (no contact)."""
    e = geo.edge
    o = held.offset_tcp
    z_contact = float(spot[2]) + 0.5 * e + float(o[2])
    yaw0 = tcp_yaw(motion.tcp())
    x, y = float(spot[0]), float(spot[1])
    motion.pose(hand_pose(x, y, z_contact + 0.12, yaw0, held.tilt))
    motion.line(hand_pose(x, y, z_contact + 0.05, yaw0, held.tilt), velocity_scale=0.6)
    g = motion.guarded_line(hand_pose(x, y, z_contact - 0.035, yaw0, held.tilt), max_speed=0.05)
    if not g.contact:
        return None
    surf = float(g.T_tcp[2, 3]) - z_contact + float(spot[2])
    motion.open(min(0.08, e + 0.015), speed=0.04)
    T_up = g.T_tcp.copy()
    T_up[2, 3] += 0.06
    motion.line(T_up, velocity_scale=0.5)
    motion.open(0.08)
    return surf


