"""The services a service needs, watched through their liveliness tokens.

A service that depends on another (the strategy on perception, kinematics, the gripper and the
robot; perception and the gripper on the robot; the referee on the sim) declares it once::

    deps = Dependencies(node, ["perception-blue", "kinematics", ROBOT])
    deps.missing()      # [] while every one is alive
    deps.reason()       # "needs sim|gateway (gone 0.4 s ago)"

A need may name alternatives, ``"sim|gateway"`` (:data:`ROBOT`): any one of them alive is enough.
Token changes arrive on a Zenoh liveliness subscriber, within milliseconds of a process dying
(the router drops its session's tokens when the connection closes); ``on_change`` is then called
with the new list of missing needs, so a status can be republished at once.
:class:`pickbus.service.ServiceRuntime` (``needs=``) turns a missing need into a DEGRADED status.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable, Sequence

import zenoh

from pickbus.bus.node import Node
from pickbus.log import kv

__all__ = ["Dependencies", "ROBOT"]

#: the robot of an arm: the sim bridge or the libfranka gateway, whichever the deployment runs
ROBOT = "sim|gateway"

_log = logging.getLogger("pickbus.deps")


class Dependencies:
    """Liveliness of the services in ``needs`` (each a name or ``a|b`` alternatives), in ``node``'s cell.

    ``on_change(missing)`` runs on a Zenoh thread whenever the set of missing needs changes; keep it
    short. Times are wall (monotonic) seconds.
    """

    def __init__(self, node: Node, needs: Sequence[str],
                 on_change: Callable[[list[str]], None] | None = None) -> None:
        self.needs = tuple(needs)
        self._names = {a for n in self.needs for a in n.split("|")}
        self._on_change = on_change
        self._lock = threading.Lock()
        # held from a token's update through its on_change: changes reach on_change in the order they
        # happened, whichever Zenoh threads deliver the tokens (``_lock`` alone is free meanwhile, so
        # on_change may read missing() and reason())
        self._deliver = threading.Lock()
        self._alive: set[str] = set()
        self._gone_at: dict[str, float] = {}  # need -> when it went missing (after having been there)
        self._missing = list(self.needs)
        self._node = node
        self._watch: zenoh.Subscriber[None] | None = node.watch_alive("*", self._on_token) if self.needs else None

    def _compute(self) -> list[str]:
        return [n for n in self.needs if not any(a in self._alive for a in n.split("|"))]

    def _on_token(self, name: str, alive: bool) -> None:
        if name not in self._names:
            return
        with self._deliver:
            self._update(name, alive)

    def _update(self, name: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self._alive.add(name)
            else:
                self._alive.discard(name)
            before, now = self._missing, self._compute()
            self._missing = now
            t = time.monotonic()
            for n in now:
                if n not in before:
                    self._gone_at[n] = t
            for n in before:
                if n not in now:
                    self._gone_at.pop(n, None)
        if now == before:
            return
        lost, back = [n for n in now if n not in before], [n for n in before if n not in now]
        if lost:
            self._node.counters.inc("dependency_lost", len(lost))
            _log.warning("dependency lost", extra=kv(needs=lost, missing=now))
        if back:
            _log.info("dependency back", extra=kv(needs=back, missing=now))
        if self._on_change is not None:
            self._on_change(list(now))

    def missing(self) -> list[str]:
        """The needs none of whose alternatives is alive now, in declaration order."""
        with self._lock:
            return list(self._missing)

    def reason(self) -> str:
        """One line for a status: ``"needs sim|gateway (gone 0.4 s ago), kinematics (not seen)"``; ``""`` if none."""
        t = time.monotonic()
        with self._lock:
            parts = [f"{n} (gone {t - self._gone_at[n]:.1f} s ago)" if n in self._gone_at else f"{n} (not seen)"
                     for n in self._missing]
        return f"needs {', '.join(parts)}" if parts else ""

    def close(self) -> None:
        watch, self._watch = self._watch, None
        if watch is not None:
            try:
                watch.undeclare()
            except Exception as exc:  # a closing session
                _log.debug("undeclare: %r", exc)
