"""Camera demand: which arm cameras someone will consume, so the sim renders nothing else.

Consumers (perception, on behalf of its clients' looks) publish a
:class:`~pickbus.v1.camera_pb2.CameraDemand` on ``robot/<arm>/camera/demand`` when whether they
want frames changes. With demand on (``pickbus sim --camera-demand on``; ``auto``, the default,
means on under lockstep time) an arm's frame at sim time t is rendered only if some requester's
demand is active from a time at or before t; the rest are counted ``camera_undemanded``. Demand
off: every frame a subscriber matches is rendered, as a real camera streams.

Under lockstep a demand published while a participant handles tick t reaches the sim before the
barrier completes (one sender's messages arrive in order), so which frames are rendered is a
function of the match, not of the machine.
"""

from __future__ import annotations

import threading
from functools import partial

from pickbus.bus import keys
from pickbus.bus.demand import MAX_REQUESTER_CHARS, MAX_REQUESTERS
from pickbus.bus.node import Node
from pickbus.v1 import camera_pb2

__all__ = ["CameraDemands", "DEMAND_MODES", "demand_on"]

DEMAND_MODES = ("auto", "on", "off")


def demand_on(mode: str, clock: str) -> bool:
    """Whether camera demand applies: ``on``, ``off``, or ``auto`` (on under lockstep time)."""
    if mode not in DEMAND_MODES:
        raise ValueError(f"camera demand {mode!r}: valid: {', '.join(DEMAND_MODES)}")
    return mode == "on" or (mode == "auto" and clock == "lockstep")


class CameraDemands:
    """The live demands per arm (requester -> from_ns), kept from the ``camera_demand`` key."""

    def __init__(self, node: Node, teams: tuple[str, ...], on: bool) -> None:
        self.on = on
        self._node = node
        self._lock = threading.Lock()
        self._by: dict[str, dict[str, int]] = {t: {} for t in teams}
        self._subs = [node.subscribe(keys.CAMERA_DEMAND, camera_pb2.CameraDemand, partial(self._on, t), arm=t)
                      for t in teams] if on else []

    def _on(self, team: str, msg: camera_pb2.CameraDemand) -> None:
        who = msg.requester
        with self._lock:
            live = self._by[team]
            full = who not in live and msg.active and len(live) >= MAX_REQUESTERS
            if not who or len(who) > MAX_REQUESTER_CHARS or full:
                self._node.counters.inc("camera_demand_refused")
                return
            if msg.active:
                live[who] = int(msg.from_ns)
            else:
                live.pop(who, None)
        self._node.counters.inc("camera_demands")

    def wanted(self, team: str, stamp_ns: int) -> bool:
        """Whether ``team``'s frame stamped ``stamp_ns`` will be consumed (always, with demand off)."""
        if not self.on:
            return True
        with self._lock:
            return any(f <= stamp_ns for f in self._by[team].values())
