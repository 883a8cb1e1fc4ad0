"""Compute cost under lockstep: how much sim time a decision is charged (``--compute-cost MODEL``,
``PICKBUS_COMPUTE_COST``).

Under lockstep time the clock waits while a participant computes, so by default thinking is free:
a plan that takes 300 ms of CPU costs no sim time, on any machine. A real cell does not wait. The
compute-cost model charges sim time for each *decision*, i.e. each motion or hand command a
client sends (:class:`pickbus.client.Arm` / :class:`pickbus.client.Gripper`): the sending thread
sleeps the charge on the bus clock before the command goes out, as if the thinking that led to it
had taken that long. A stop is never charged (it is a reaction, and braking is the bridge's).

=================  ==================================================================  ==============
model              charge per decision                                                 deterministic
=================  ==================================================================  ==============
``zero``           none (the default)                                                  yes
``fixed:S``        ``S`` sim seconds (0 <= S <= 10)                                    yes
``measured[:K]``   ``K`` (default 1, 0 < K <= 100) x the CPU seconds the sending       no: it depends
                   thread spent since its previous decision (``time.thread_time``)     on the machine
=================  ==================================================================  ==============

In realtime the model is ignored: the compute already costs real time there.
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pickbus.errors import ConfigError

if TYPE_CHECKING:
    from pickbus.bus.node import Node

__all__ = ["ComputeCost", "MODELS", "ENV", "MAX_FIXED_S", "MAX_SCALE", "charge"]

ENV = "PICKBUS_COMPUTE_COST"
MODELS = ("zero", "fixed:S", "measured[:K]")
MAX_FIXED_S = 10.0
MAX_SCALE = 100.0

_marks = threading.local()  # the thread CPU time of each thread's previous decision (measured)


@dataclass(frozen=True)
class ComputeCost:
    """One compute-cost model: ``kind`` zero | fixed | measured, and its ``value`` (sim s for
    fixed, the factor K for measured)."""

    kind: str = "zero"
    value: float = 0.0

    @classmethod
    def parse(cls, text: str) -> "ComputeCost":
        """``zero``, ``fixed:S`` or ``measured[:K]``; ConfigError lists the valid forms."""
        t = (text or "zero").strip().lower()
        name, _, arg = t.partition(":")
        try:
            if name == "zero" and not arg:
                return cls()
            if name == "fixed" and arg:
                s = float(arg)
                if math.isfinite(s) and 0.0 <= s <= MAX_FIXED_S:
                    return cls("fixed", s)
            if name == "measured":
                k = float(arg) if arg else 1.0
                if math.isfinite(k) and 0.0 < k <= MAX_SCALE:
                    return cls("measured", k)
        except ValueError:
            pass
        raise ConfigError(f"compute cost {text!r}; valid: {', '.join(MODELS)} "
                          f"(0 <= S <= {MAX_FIXED_S:g} sim s, 0 < K <= {MAX_SCALE:g})")

    @classmethod
    def from_env(cls) -> "ComputeCost":
        return cls.parse(os.environ.get(ENV, ""))

    @property
    def deterministic(self) -> bool:
        return self.kind != "measured"

    def __str__(self) -> str:
        return "zero" if self.kind == "zero" else f"{self.kind}:{self.value:g}"

    def cost_s(self, thread_cpu_s: float) -> float:
        """Sim seconds to charge a decision whose thread computed ``thread_cpu_s`` CPU s for it."""
        if self.kind == "fixed":
            return self.value
        if self.kind == "measured":
            return self.value * max(0.0, thread_cpu_s)
        return 0.0


def charge(node: "Node") -> float:
    """Charge the calling thread's decision under ``node``'s compute-cost model: sleep the cost on
    the bus clock (lockstep only; realtime and ``zero`` return 0 at once). Returns the sim s
    charged; counted ``compute_charged`` and ``compute_charged_ms``."""
    model = node.compute_cost
    if model.kind == "zero" or not node.clock.lockstep:
        return 0.0
    now_cpu = time.thread_time()
    last = getattr(_marks, "cpu", None)
    spent = now_cpu - last if last is not None else 0.0
    cost = model.cost_s(spent)
    if cost > 0:
        node.clock.sleep(cost)
        node.counters.inc("compute_charged")
        node.counters.inc("compute_charged_ms", int(round(cost * 1e3)))
    _marks.cpu = time.thread_time()
    return cost
