"""Declared wiring: what a service reads and writes, as rows of the key table (:mod:`pickbus.bus.keys`).

Each service declares one :class:`Wiring` beside its entry point (``WIRING`` in
``services/<name>/wiring.py``, ``bridge/sim/wiring.py``, ...); the explicit registry
:data:`pickbus.launch.wiring.REGISTRY` collects them by verb, and ``pickbus graph --check`` checks a
compose profile against them (every required input of a started service is an output of another).

Inputs: rows of the key table. Output: the :class:`Wiring` value type, nothing on the bus.

How a row is used follows from its kind: an input ``query`` row is asked (a client), an output
``query`` row is answered (the queryable); any other input row is subscribed to (or read from a
latch), any other output row is published (a ``sub`` row such as ``joint_target`` is published by
its client and subscribed to by the robot). A row with ``{arm}`` is bound to the arms of the
service's instance (``perception-blue`` reads ``robot/blue/camera/image``). The liveliness token and
the service's own ``<service>/status`` are implicit (every service has them).
"""

from __future__ import annotations

from dataclasses import dataclass

from pickbus.bus.keys import KeySpec

__all__ = ["Wiring"]


@dataclass(frozen=True)
class Wiring:
    """One service's declared inputs and outputs.

    inputs: rows the service needs: a deployment that starts it must start a producer of each (for
        an arm-bound row, of each of the instance's arms).
    optional: rows it reads when someone produces them (commands a bridge follows, the match start,
        what a viewer shows): never a reason to fail a check.
    outputs: rows it publishes or answers.
    reads_all: it reads every key of the cell (``pickbus/<cell>/**``: the recorder), all optional.
    """

    inputs: tuple[KeySpec, ...] = ()
    optional: tuple[KeySpec, ...] = ()
    outputs: tuple[KeySpec, ...] = ()
    reads_all: bool = False

    def __post_init__(self) -> None:
        for what, rows in (("inputs", self.inputs), ("optional", self.optional), ("outputs", self.outputs)):
            names = [r.name for r in rows]
            tokens = [r.name for r in rows if r.kind == "token"]
            if tokens:
                raise ValueError(f"wiring {what}: {tokens} are liveliness tokens (implicit, not declared)")
            if len(set(names)) != len(names):
                raise ValueError(f"wiring {what}: a row is listed twice in {names}")
        both = {r.name for r in self.inputs} & {r.name for r in self.optional}
        if both:
            raise ValueError(f"wiring: {sorted(both)} both required and optional")

    @property
    def reads(self) -> tuple[KeySpec, ...]:
        """Every declared input, required first."""
        return (*self.inputs, *self.optional)
