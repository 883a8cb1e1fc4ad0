"""The bus clock: sim time when ``pickbus/<cell>/clock`` is published, wall time otherwise.

Every service asks this clock for time and sleeps on it, never ``time.time()``/``time.sleep()``,
so a match can run faster (or slower) than real time and still be right. Once a sim clock has been
seen, the clock stays on sim time (a paused sim pauses every sleeper).
"""

from __future__ import annotations

import threading
import time

__all__ = ["BusClock"]


class BusClock:
    """Seconds as floats, nanoseconds as ints. Fed by :meth:`update` from the clock subscriber."""

    def __init__(self) -> None:
        self._cond = threading.Condition()
        self._sim_ns: int | None = None
        self._closed = False

    @property
    def source(self) -> str:
        """``"sim"`` once a sim clock arrived, ``"wall"`` before."""
        return "sim" if self._sim_ns is not None else "wall"

    def update(self, sim_time_ns: int) -> None:
        """Advance sim time (never backwards, except a restart to a smaller time resets it)."""
        with self._cond:
            self._sim_ns = int(sim_time_ns)
            self._cond.notify_all()

    def now_ns(self) -> int:
        sim = self._sim_ns
        return sim if sim is not None else time.time_ns()

    def now(self) -> float:
        """Bus time in seconds."""
        return self.now_ns() * 1e-9

    def wait_for_sim(self, timeout_s: float) -> bool:
        """Block (wall time) until a sim clock arrives; False on timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._sim_ns is None and not self._closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return self._sim_ns is not None

    def sleep_until(self, t_s: float, wall_timeout_s: float | None = None) -> bool:
        """Sleep until bus time ``t_s``. Returns False if the wall timeout (if any) or close hit first."""
        target = int(t_s * 1e9)
        deadline = None if wall_timeout_s is None else time.monotonic() + wall_timeout_s
        while True:
            with self._cond:
                if self._closed:
                    return False
                if self._sim_ns is None:
                    wait = (target - time.time_ns()) * 1e-9
                    if wait <= 0:
                        return True
                else:
                    if self._sim_ns >= target:
                        return True
                    wait = 0.05  # re-check at least every 50 ms wall
                if deadline is not None:
                    left = deadline - time.monotonic()
                    if left <= 0:
                        return False
                    wait = min(wait, left)
                self._cond.wait(min(wait, 0.05))

    def sleep(self, dt_s: float, wall_timeout_s: float | None = None) -> bool:
        """Sleep ``dt_s`` seconds of bus time."""
        return self.sleep_until(self.now() + max(0.0, dt_s), wall_timeout_s)

    def close(self) -> None:
        """Wake every sleeper (they return False)."""
        with self._cond:
            self._closed = True
            self._cond.notify_all()
