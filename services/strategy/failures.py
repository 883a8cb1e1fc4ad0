"""Failure memory: no step of the match is tried a third time the same way.

A step that can fail the same way again (a placement onto the same stack level with the same block
and the same approach, a periodic capture at the same pose) names its *plan* (a hashable
signature of what it would do) before acting. :class:`FailureMemory` counts the failures of each
(step, plan); the step's handler takes the first of its :class:`Option` ladder whose plan has
failed fewer times than the option's ``limit`` (two for a retry of the same plan, one for an
action like "set the block down and pick it again"), so after two identical failures the next try
is something else, and when the whole ladder is spent the handler does what its last rung says
(set the block aside, mark the stack full, another place). A success of the step clears its
counts. The issue that asked for it (28): a resumed strategy went PLACE -> RECOVER -> PLACE ten
times in 90 s with the same plan.

Pure bookkeeping (no bus, no clock): the state machine records, its handlers choose.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Hashable, Sequence

__all__ = ["Failure", "FailureMemory", "Option", "LIMIT"]

#: Failures of one plan after which it is not tried again.
LIMIT = 2


@dataclass(frozen=True)
class Option:
    """One rung of a step's ladder: its name and how often its plan may fail before the next rung."""

    name: str
    limit: int = LIMIT


@dataclass(frozen=True)
class Failure:
    """One recorded failure: the step (state name), the plan's signature, why, bus time (s)."""

    step: str
    plan: Hashable
    why: str
    t_s: float


class FailureMemory:
    """Counts of failures per (step, plan); see the module doc."""

    def __init__(self) -> None:
        self._counts: dict[tuple[str, Hashable], int] = {}
        self.history: list[Failure] = []

    def record(self, step: str, plan: Hashable, why: str, t_s: float) -> int:
        """One more failure of ``plan`` in ``step``; returns how many it has had."""
        k = (step, plan)
        self._counts[k] = self._counts.get(k, 0) + 1
        self.history.append(Failure(step, plan, why, t_s))
        return self._counts[k]

    def count(self, step: str, plan: Hashable) -> int:
        return self._counts.get((step, plan), 0)

    def choose(self, step: str, base: Hashable, ladder: Sequence[Option]) -> Option | None:
        """The first option whose plan ``(base, option.name)`` has failed fewer than its ``limit``
        times in ``step``; None when the whole ladder is spent."""
        for o in ladder:
            if self.count(step, (base, o.name)) < o.limit:
                return o
        return None

    def spent(self, step: str, base: Hashable, ladder: Sequence[Option]) -> list[str]:
        """The options of ``ladder`` already used up for ``base`` (for the log)."""
        return [o.name for o in ladder if self.count(step, (base, o.name)) >= o.limit]

    def clear(self, step: str) -> None:
        """The step succeeded: forget its failures (its plans may be tried afresh)."""
        for k in [k for k in self._counts if k[0] == step]:
            del self._counts[k]

    def worst(self) -> int:
        """The most failures any one plan has had (0 when none): never above its limit."""
        return max(self._counts.values(), default=0)
