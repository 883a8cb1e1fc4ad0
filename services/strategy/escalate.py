"""What a placement does after it failed: the PLACE ladder over :class:`.failures.FailureMemory`.

A placement's plan is (stack level, block, approach). Its ladder, each rung taken while its plan
has failed fewer times than its limit (:data:`PLACE_LADDER`):

1. ``direct``: :func:`.stacking.place_block` as always (two tries);
2. ``guarded``: the in-hand height not trusted: a higher approach whose last leg is guarded (two);
3. ``regrasp``: set the block down on the spare site and pick it again (RECENTRE), once;
4. ``regrasped``: the guarded placement with the new grasp (two);
5. spent: :func:`set_aside` puts the block down beside the spare site and goes on with the match;
   when two blocks were set aside at one level, the stack is taken as full (nothing more is put on
   it: PARK, as an unreachable top does).

Every policy places through it (the PLACE state is theirs in common).
"""

from __future__ import annotations

import logging
from typing import Callable

import numpy as np

from pickbus.bus.node import Node
from pickbus.log import kv

from .failures import Option
from .model import MatchModel, MatchPorts
from .stacking import HeldBlock, set_down
from .states import State

__all__ = ["PLACE_LADDER", "place_plan", "set_aside", "ASIDE_OFFSET_M"]

_log = logging.getLogger("pickbus.strategy.escalate")

PLACE_LADDER = (Option("direct"), Option("guarded"), Option("regrasp", limit=1), Option("regrasped"))

#: m from the spare site (away from the base side) where a block that cannot be placed is left.
ASIDE_OFFSET_M = 0.10


def place_plan(m: MatchModel, node: Node, held: HeldBlock) -> tuple[tuple[int, str], Option | None]:
    """The placement's base signature (level, block) and the rung to take (None: ladder spent);
    a rung past the first is logged (``escalate``) with the ones used up."""
    base = (m.stack.count, held.name)
    opt = m.failures.choose(State.PLACE.value, base, PLACE_LADDER)
    if opt is not PLACE_LADDER[0]:
        spent = m.failures.spent(State.PLACE.value, base, PLACE_LADDER)
        node.counters.inc("place_escalated")
        _log.warning("placement escalates", extra=kv(event="escalate", step="PLACE", level=base[0], block=base[1],
                                                     spent=spent, now=None if opt is None else opt.name))
    return base, opt


def set_aside(m: MatchModel, io: MatchPorts, held: HeldBlock, base: tuple[int, str],
              after_stack: Callable[[], tuple[State, str]]) -> tuple[State, str]:
    """The ladder is spent: put ``held`` down beside the spare site (hand free) and go on
    (``after_stack``: the state machine's next step with the hand free)."""
    geo = m.geo
    spot = geo.spare_site() + np.array([0.0, ASIDE_OFFSET_M * geo.side, 0.0])
    surf = set_down(io.motion, geo, held, spot)
    m.held = None
    io.node.counters.inc("set_aside")
    level = base[0]
    m.aside.setdefault(level, set()).add(held.name)
    how = "set aside" if surf is not None else "no contact setting it aside (released above the table)"
    if surf is None:
        io.motion.open()
    if len(m.aside[level]) >= 2:
        m.stack.full = True
        return State.PARK, (f"{held.name} {how}: every placement plan failed at level {level + 1}, "
                            f"for {len(m.aside[level])} blocks: the stack takes no more")
    nxt, why = after_stack()
    return nxt, f"{held.name} {how}: every placement plan failed at level {level + 1}; {why}"
