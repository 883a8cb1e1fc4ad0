"""An ordered sender: one thread that puts a node's samples on the wire, in the order they were given.

The sim's loop publishes about 200 samples a sim second (joint state, clock, motion and gripper
state, truth, images) and each Zenoh put through the router costs it 0.07-0.2 ms of wall time on
the 2-core machine, time in which its physics waits. Zenoh's put runs without the GIL, so handing
the encoded bytes to a thread of their own lets the puts run on the other core while the loop steps
on (:meth:`pickbus.bus.node.Node.defer_puts`).

Order is kept: every put of the node goes through the one FIFO, so a receiver sees them exactly as
if they had been put from the loop (the lockstep barrier's argument needs the sim's samples of a
tick before its release). The queue is bounded (:data:`MAX_QUEUED`): a loop that outruns the wire
waits for room (back-pressure, never a drop). :meth:`flush` waits until everything given is on
the wire; :meth:`close` flushes and ends the thread.
"""

from __future__ import annotations

import collections
import logging
import threading
from typing import Any

__all__ = ["OrderedSender", "MAX_QUEUED"]

_log = logging.getLogger("pickbus.bus.sender")

#: samples queued at most before :meth:`OrderedSender.put` waits for room
MAX_QUEUED = 2048


class OrderedSender:
    """A FIFO of ``(zenoh publisher, bytes)`` drained by one daemon thread (thread-safe)."""

    def __init__(self, name: str = "sender", max_queued: int = MAX_QUEUED) -> None:
        if max_queued < 1:
            raise ValueError(f"max_queued must be >= 1, got {max_queued}")
        self._q: collections.deque[tuple[Any, bytes]] = collections.deque()
        self._cond = threading.Condition()
        self._max = max_queued
        self._busy = False
        self._closed = False
        self.sent = 0
        self.waits = 0  #: puts that waited for room (the wire was the bottleneck)
        self.errors = 0
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def put(self, publisher: Any, data: bytes) -> None:
        """Queue ``data`` for ``publisher.put`` after everything queued before it."""
        with self._cond:
            closed = self._closed
            if not closed and len(self._q) >= self._max:
                self.waits += 1
                while len(self._q) >= self._max and not self._closed:
                    self._cond.wait(0.5)
            if not closed:
                self._q.append((publisher, data))
                self._cond.notify_all()
                return
        publisher.put(data)  # closed (the node is shutting down): straight out, after the flushed rest

    def _run(self) -> None:
        while True:
            with self._cond:
                while not self._q and not self._closed:
                    self._busy = False
                    self._cond.notify_all()
                    self._cond.wait()
                if not self._q:
                    self._busy = False
                    self._cond.notify_all()
                    return
                pub, data = self._q.popleft()
                self._busy = True
                self._cond.notify_all()
            try:
                pub.put(data)
                self.sent += 1
            except Exception as exc:  # an undeclared publisher at shutdown: count, never stop the queue
                self.errors += 1
                _log.debug("put failed: %r", exc)

    def flush(self, timeout_s: float = 5.0) -> bool:
        """Wait (wall s) until every queued sample is on the wire; False on the timeout."""
        with self._cond:
            return self._cond.wait_for(lambda: not self._q and not self._busy, timeout=timeout_s)

    def close(self, timeout_s: float = 5.0) -> None:
        """Flush, then end the thread."""
        self.flush(timeout_s)
        with self._cond:
            self._closed = True
            self._cond.notify_all()
        self._thread.join(timeout=timeout_s)
