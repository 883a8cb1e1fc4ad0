"""Waiting for services to come or go, on their liveliness tokens (an event, not a polled listing).

:class:`AliveWatch` declares one liveliness subscriber with history (the tokens already present
arrive first, then every appearance and disappearance) and keeps the set of live services it saw;
:meth:`AliveWatch.wait` returns as soon as the wanted state holds, so a test that restarts a router
or cuts a link learns of the services' return the moment their tokens cross, not at its next
listing round. :func:`wait_alive` is one wait for presence on a watch of its own.

Absence (``present=False``) is absence as the watch saw it: the watch's history arrives after its
declaration, so before it has arrived "none of them" holds vacuously. Keep one watch across the
test and wait for the services' presence on it first (then their disappearance is an event the
watch receives); a fresh watch is only for presence.
"""

from __future__ import annotations

import threading
from typing import Collection

from pickbus.bus.node import Node

__all__ = ["AliveWatch", "wait_alive"]


class AliveWatch:
    """The services alive in ``node``'s cell, as their liveliness tokens come and go, from now
    until :meth:`close` (a context manager)."""

    def __init__(self, node: Node) -> None:
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._watch = node.watch_alive("*", self._on_token)

    def _on_token(self, name: str, up: bool) -> None:
        with self._cond:
            (self._alive.add if up else self._alive.discard)(name)
            self._cond.notify_all()

    def wait(self, want: Collection[str], *, present: bool = True, timeout_s: float) -> list[str]:
        """Wait until every service of ``want`` is alive (``present``), or none is
        (``present=False``, see the module docstring), at most ``timeout_s`` wall seconds (live
        processes: their start-up and reconnection run on the wall clock). The services alive at
        the end, sorted, whether or not the wait succeeded (the caller asserts on them and prints
        them)."""
        wanted = set(want)

        def done() -> bool:
            return wanted <= self._alive if present else not wanted & self._alive

        with self._cond:
            self._cond.wait_for(done, timeout_s)
            return sorted(self._alive)

    def close(self) -> None:
        self._watch.undeclare()

    def __enter__(self) -> AliveWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_alive(node: Node, want: Collection[str], *, timeout_s: float) -> list[str]:
    """Wait until every service of ``want`` is alive in ``node``'s cell, at most ``timeout_s``
    wall seconds; the services alive at the end, sorted (see :meth:`AliveWatch.wait`)."""
    with AliveWatch(node) as watch:
        return watch.wait(want, timeout_s=timeout_s)
