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
from typing import TYPE_CHECKING

import numpy as np

from pickbus.log import kv

from .failures import Option
from .stacking import HeldBlock, set_down
from .states import State

if TYPE_CHECKING:
    from .match_fsm import MatchFsm

__all__ = ["PLACE_LADDER", "place_plan", "set_aside", "ASIDE_OFFSET_M"]

_log = logging.getLogger("pickbus.strategy.escalate")

PLACE_LADDER = (Option("direct"), Option("guarded"), Option("regrasp", limit=1), Option("regrasped"))

#: m from the spare site (away from the base side) where a block that cannot be placed is left.
ASIDE_OFFSET_M = 0.10


def place_plan(fsm: "MatchFsm", held: HeldBlock) -> tuple[tuple[int, str], Option | None]:
    """The placement's base signature (level, block) and the rung to take (None: ladder spent);
    a rung past the first is logged (``escalate``) with the ones used up."""
    base = (fsm.stack.count, held.name)
    opt = fsm.failures.choose(State.PLACE.value, base, PLACE_LADDER)
    if opt is not PLACE_LADDER[0]:
        spent = fsm.failures.spent(State.PLACE.value, base, PLACE_LADDER)
        fsm.node.counters.inc("place_escalated")
        _log.warning("placement escalates", extra=kv(event="escalate", step="PLACE", level=base[0], block=base[1],
                                                     spent=spent, now=None if opt is None else opt.name))
    return base, opt


def set_aside(fsm: "MatchFsm", held: HeldBlock, base: tuple[int, str]) -> tuple[State, str]:
    """The ladder is spent: put ``held`` down beside the spare site (hand free) and go on."""
    geo = fsm.geo
    spot = geo.spare_site() + np.array([0.0, ASIDE_OFFSET_M * geo.side, 0.0])
    surf = set_down(fsm.motion, geo, held, spot)
    fsm.held = None
    fsm.node.counters.inc("set_aside")
    level = base[0]
    fsm.aside.setdefault(level, set()).add(held.name)
    how = "set aside" if surf is not None else "no contact setting it aside (released above the table)"
    if surf is None:
        fsm.motion.open()
    if len(fsm.aside[level]) >= 2:
        fsm.stack.full = True
        return State.PARK, (f"{held.name} {how}: every placement plan failed at level {level + 1}, "
                            f"for {len(fsm.aside[level])} blocks: the stack takes no more")
    nxt, why = fsm._after_stack()
    return nxt, f"{held.name} {how}: every placement plan failed at level {level + 1}; {why}"
