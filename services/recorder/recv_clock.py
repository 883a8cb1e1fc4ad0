"""Receive times on the bus clock for the recorder's ``log_time`` (see :class:`RecvClock`)."""

from __future__ import annotations

import math
import threading
import time

__all__ = ["RecvClock", "MAX_RTF"]

#: the largest real-time factor taken from a clock tick; a tick's factor that is not finite or not
#: in (0, MAX_RTF] (a malformed or hostile ``Clock``) extrapolates at 1 (found by the fuzz bench:
#: an infinite factor made every receive time fail)
MAX_RTF = 1000.0


class RecvClock:
    """Receive times on the bus clock (thread-safe).

    mode ``wall``: wall time. mode ``sim``: the last sim clock tick extrapolated with the wall clock
    (times the real-time factor, at most ``max_extrapolate_ns`` past the tick, never backwards).
    mode ``pending`` (``--time-source auto``/``sim`` before the first clock): :meth:`now_ns` returns
    ``-wall_ns``, a provisional stamp the writer resolves once the source is decided: the first
    clock tick makes it ``sim`` (provisional stamps become that tick's time), :meth:`decide_wall`
    makes it ``wall`` (provisional stamps become their wall time).
    """

    def __init__(self, source: str = "wall", max_extrapolate_ns: int = 50_000_000) -> None:
        if source not in ("auto", "sim", "wall"):
            raise ValueError(f"time source {source!r} is not one of auto, sim, wall")
        self.requested = source
        self.mode = "wall" if source == "wall" else "pending"
        self.max_extrapolate_ns = max_extrapolate_ns
        self.first_sim_ns = 0
        self.reason = "requested" if source == "wall" else ""
        self._cond = threading.Condition()
        self._sim: int | None = None
        self._mono = 0
        self._rtf = 1.0
        self._paused = False
        self._last = 0

    @property
    def source(self) -> str:
        return self.mode

    @property
    def has_sim(self) -> bool:
        return self._sim is not None

    def on_clock(self, sim_ns: int, rtf: float = 1.0, paused: bool = False) -> None:
        with self._cond:
            if self._sim is not None and sim_ns < self._sim - 1_000_000_000:
                self._last = 0  # the sim restarted: time may go back once
            self._sim = int(sim_ns)
            self._mono = time.monotonic_ns()
            self._rtf = float(rtf) if math.isfinite(rtf) and 0.0 < rtf <= MAX_RTF else 1.0
            self._paused = paused
            if self.mode == "pending":
                self.mode = "sim"
                self.first_sim_ns = int(sim_ns)
                self.reason = "bus clock seen"
                self._last = 0
                self._cond.notify_all()

    def decide_wall(self, reason: str) -> bool:
        """Settle a pending source on wall time (False if it was already decided)."""
        with self._cond:
            if self.mode != "pending" or self.requested == "sim":
                return False
            self.mode = "wall"
            self.reason = reason
            self._cond.notify_all()
            return True

    def wait_decided(self, timeout_s: float) -> bool:
        with self._cond:
            if self.mode == "pending":
                self._cond.wait(timeout_s)
            return self.mode != "pending"

    def resolve(self, t: int) -> int:
        """A provisional (negative) stamp as a log time, once decided; other stamps unchanged."""
        if t >= 0:
            return t
        return self.first_sim_ns if self.mode == "sim" else -t

    def now_ns(self) -> int:
        with self._cond:
            mode = self.mode
            if mode == "pending":
                return -time.time_ns()
            if mode == "wall" or self._sim is None:
                t = time.time_ns()
            else:
                dt = 0 if self._paused else int((time.monotonic_ns() - self._mono) * self._rtf)
                t = self._sim + min(dt, self.max_extrapolate_ns)
            if t < self._last:
                t = self._last
            self._last = t
            return t
