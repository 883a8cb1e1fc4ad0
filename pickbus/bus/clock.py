"""The bus clock: sim time when ``pickbus/<cell>/clock`` is published, wall time otherwise; and the
one place a service thread waits.

Every service asks this clock for time and waits on it, never ``time.time()``/``time.sleep()``,
so a match can run faster (or slower) than real time and still be right. Once a sim clock has been
seen, the clock stays on sim time (a paused sim pauses every sleeper).

:meth:`BusClock.wait` is the one wait: for a condition over the node's messages (its subscribers
notify the same condition), with a deadline on the bus clock and/or a wall-clock guard. Under
lockstep time (:mod:`pickbus.bus.lockstep`) the clock is set by the releases, and a registered
thread's wait tells the barrier what it waits for (its deadline, the keys whose messages may wake
it, the query it awaits); wall guards do not apply there (a match is a function of its seed).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:
    from pickbus.bus.lockstep import LockstepAgent

__all__ = ["BusClock"]


def _true() -> bool:
    return False


class BusClock:
    """Seconds as floats, nanoseconds as ints. Fed by :meth:`update` from the clock subscriber
    (or, under lockstep, by the releases)."""

    def __init__(self, cond: threading.Condition | None = None) -> None:
        self.cond = cond or threading.Condition(threading.RLock())
        self._sim_ns: int | None = None
        self._closed = False
        #: set by the node when this process is a lockstep participant
        self.agent: "LockstepAgent | None" = None

    @property
    def source(self) -> str:
        """``"sim"`` once a sim clock arrived, ``"wall"`` before."""
        return "sim" if self._sim_ns is not None else "wall"

    @property
    def lockstep(self) -> bool:
        """True when this clock is a lockstep participant's (set by releases, waits hold the barrier)."""
        return self.agent is not None

    @property
    def closed(self) -> bool:
        return self._closed

    def update(self, sim_time_ns: int) -> None:
        """Advance sim time (never backwards, except a restart to a smaller time resets it)."""
        with self.cond:
            self._sim_ns = int(sim_time_ns)
            self.cond.notify_all()

    def now_ns(self) -> int:
        sim = self._sim_ns
        return sim if sim is not None else time.time_ns()

    def now(self) -> float:
        """Bus time in seconds."""
        return self.now_ns() * 1e-9

    def wait(self, pred: Callable[[], bool] = _true, *, timeout_s: float | None = None,
             wall_timeout_s: float | None = None, on: tuple[str, ...] = (), awaiting: str = "",
             until_ns: int | None = None) -> bool:
        """Wait until ``pred()`` (True), ``timeout_s`` of bus time or ``wall_timeout_s`` of wall time
        passed, bus time ``until_ns`` came, or the clock closed (False). ``pred`` is evaluated
        holding :attr:`cond`, after every message of this node and every clock tick.

        on: the key expressions whose messages may make ``pred`` true (a lockstep hint: the barrier
        releases a tick that carries one); empty with no deadline means any message.
        """
        deadline = None if timeout_s is None else self.now_ns() + int(max(0.0, timeout_s) * 1e9)
        if until_ns is not None:
            deadline = until_ns if deadline is None else min(deadline, until_ns)
        return self._wait(pred, deadline, wall_timeout_s, on, awaiting)

    def _wait(self, pred: Callable[[], bool], deadline_ns: int | None, wall_timeout_s: float | None,
              on: tuple[str, ...], awaiting: str) -> bool:
        agent = self.agent
        wall_end = None if wall_timeout_s is None else time.monotonic() + wall_timeout_s
        with self.cond:
            while True:
                if self._closed:
                    return False
                if pred():
                    return True
                now = self.now_ns()
                if deadline_ns is not None and now >= deadline_ns:
                    return False
                if agent is not None and agent.begin_wait(deadline_ns or 0, on or (() if deadline_ns else ("**",)),
                                                          awaiting):
                    self.cond.wait(1.0)  # woken by every release, reply and message; 1 s: a re-check
                    agent.end_wait()
                    continue
                if wall_end is not None:
                    left = wall_end - time.monotonic()
                    if left <= 0:
                        return False
                else:
                    left = 0.05
                step = min(left, 0.05)
                if self._sim_ns is None and deadline_ns is not None:
                    step = min(step, max(1e-4, (deadline_ns - now) * 1e-9))
                self.cond.wait(step)

    def wait_for_sim(self, timeout_s: float) -> bool:
        """Block (wall time) until a sim clock arrives; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while self._sim_ns is None and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self.cond.wait(min(left, 0.1))
        return self._sim_ns is not None

    def sleep_until(self, t_s: float, wall_timeout_s: float | None = None) -> bool:
        """Sleep until bus time ``t_s``. Returns False if the wall timeout (if any) or close hit first."""
        target = int(t_s * 1e9)
        return self._wait(lambda: self.now_ns() >= target, target, None if self.agent else wall_timeout_s, (), "")

    def sleep(self, dt_s: float, wall_timeout_s: float | None = None) -> bool:
        """Sleep ``dt_s`` seconds of bus time."""
        return self.sleep_until(self.now() + max(0.0, dt_s), wall_timeout_s)

    def close(self) -> None:
        """Wake every sleeper (they return False)."""
        with self.cond:
            self._closed = True
            self.cond.notify_all()
