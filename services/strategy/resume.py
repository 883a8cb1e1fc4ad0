"""The RESUME state: a strategy that starts mid-match (a restart or a swap) rebuilds its model.

:func:`resume` is the RESUME state of a strategy that starts mid-match (a restart or a swap):

1. the predecessor's StrategyState, when one of this team is on the bus (the launcher's latch keeps
   it while no strategy runs; :mod:`.state_msg`), seeds the model: stack height and top pose, static blocks taken, the
   camera correction, the counters;
2. the gripper says whether a block is held (a block in the hand is placed first, recentred since
   its offset in the hand is unknown);
3. brake, then lift the hand straight up: 6 cm, and with a block in the hand at least 15 cm above
   the believed stack top (it may have been stopped just above it);
4. without a seed the stack is measured from high above the goal platform (the camera above the
   stack); with the hand free, then the close check of :func:`.rebuild.check_stack` (MEASURE_TOP's),
   which adopts a stack higher than believed and notices a toppled one (with a block in the hand,
   MEASURE_TOP does it right after that block is placed);
5. with the hand free, the static platform is looked at: the static blocks not seen there are done.

Without a StrategyState (a crash before the first publish, no launcher) steps 2-5 rebuild what the
match needs from observation; the camera correction is then the nominal mounting when the stack is
not empty (exact in an unperturbed cell, a few mm off with ``--perturb``), and calibrated on the
first block by the normal CALIBRATE step when it is.
"""

from __future__ import annotations

import logging
from typing import Callable

import numpy as np

from pickbus.log import kv
from pickbus.v1 import match_pb2

from .model import MatchModel, MatchPorts
from .motion import MotionFailed
from .rebuild import check_stack, corrected
from .stacking import HeldBlock, PlacedBlock, look_at
from .state_msg import restore
from .states import State
from .static import spot_static

__all__ = ["resume", "RESUME_AFTER_S"]

_log = logging.getLogger("pickbus.strategy.resume")

#: A strategy that starts later than this (bus s) after the match start resumes (RESUME) instead of
#: playing from INIT: the match has been going on without it.
RESUME_AFTER_S = 2.0


def _lift(m: MatchModel, io: MatchPorts, holding: bool) -> None:
    """Brake, then straight up (never a free joint move: the arm stopped wherever it was): 6 cm, and
    with a block in the hand at least 15 cm above the believed stack top, clear of it."""
    io.motion.halt()
    try:
        T = io.motion.tcp()
        up = T.copy()
        z = float(T[2, 3]) + 0.06
        if holding and float(np.linalg.norm(T[:2, 3] - m.stack.top_xy())) < 0.15:
            z = max(z, m.stack.top_z() + 0.15)
        up[2, 3] = min(0.75, z)
        io.motion.line(up, velocity_scale=0.4, max_speed=0.1)
    except MotionFailed as exc:
        io.node.counters.inc("resume_no_lift")
        _log.warning("could not lift on resume", extra=kv(error=str(exc)))


def _stack_from_high(m: MatchModel, io: MatchPorts) -> int:
    """Blocks standing on the goal platform seen from high above it (a model without a seed): the
    highest block seen within 5 cm of the stack axis gives the level (a far look's depth is a few
    mm off, so no flatness or level tolerance is asked of it); the close check then confirms it."""
    g = m.geo.goal_xyz
    edge = m.geo.edge
    axis = m.stack.site[:2]
    for dist in (0.5, 0.42, 0.36):
        views = corrected(look_at(io.motion, io.perceiver, m.geo, g[:2], float(g[2]), dist), m.corr)
        top_ok = float(g[2]) + dist - 0.1  # not the block in the hand, just below the camera
        near = [(float(p[2]), n, p) for n, (p, _R) in views.items()
                if float(np.linalg.norm(p[:2] - axis)) < 0.05 and float(p[2]) < top_ok]
        if not near:
            continue
        z, name, p = max(near, key=lambda v: v[0])
        level = int(round((z - m.stack.goal_top_z) / edge + 0.5))
        if level < 1:
            continue
        xy = p[:2].copy()
        m.stack.blocks = [PlacedBlock(name if k == level else f"level{k}?", "static", xy,
                                      m.stack.goal_top_z + k * edge, 0.0) for k in range(1, level + 1)]
        m.placed_names |= {b.name for b in m.stack.blocks}
        io.node.counters.inc("resume_stack_seen_high")
        return level
    return 0


def resume(m: MatchModel, io: MatchPorts, prior: match_pb2.StrategyState | None,
           after_stack: Callable[[], tuple[State, str]]) -> tuple[State, str]:
    """The RESUME state (see the module doc): the next state and why."""
    io.node.counters.inc("resumed")
    seeded = prior is not None
    if prior is not None:
        restore(m, prior)
    holding = io.motion.holding()
    _lift(m, io, holding)
    if holding:
        m.held = HeldBlock("held?", "dynamic", np.zeros(3), centred=False)
    high = None if seeded else _stack_from_high(m, io)
    verdict = "seeded" if seeded else "seen from high"
    chk = None
    if not holding:  # with a block in the hand, the close look waits for MEASURE_TOP after placing it
        chk = check_stack(io.motion, io.perceiver, m.geo, m.stack, m.corr)
        verdict = chk.verdict
        if chk.verdict == "toppled":
            m.fallen = chk.fallen
    if not m.corr.calibrated and m.stack.count > 0:
        # nothing to read the correction back from and no empty platform to calibrate on: the
        # nominal mounting (exact in an unperturbed cell; a few mm off with --perturb)
        m.corr.calibrated = True
        io.node.counters.inc("resume_nominal_camera")
    if not holding:
        gave_up = m.given_up()
        try:
            seen = {t.name for t in spot_static(io.motion, io.perceiver, m.geo, m.corr, set())}
            m.static_done |= m.static_names() - seen - gave_up
        except MotionFailed as exc:
            _log.warning("static platform not looked at on resume", extra=kv(error=str(exc)))
    why = (f"resumed at t={io.node.clock.now():.1f} s ({'from the predecessor state' if seeded else 'from observation'}): "
           f"stack {m.stack.count} ({verdict}{'' if high is None else f', {high} seen from high'}), "
           f"static left {4 - len(m.static_done)}, holding {holding}, calibrated {m.corr.calibrated}")
    _log.info("resume", extra=kv(event="resume", seeded=seeded, stack=m.stack.count, verdict=verdict,
                                 static_done=sorted(m.static_done), holding=holding, t=round(io.node.clock.now(), 2)))
    if m.held is not None:
        return State.PLACE, why + "; the held block first"
    if chk is not None and chk.verdict == "toppled" and chk.fallen:
        return State.REBUILD, why
    return after_stack()[0], why
