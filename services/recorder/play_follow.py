"""``pickbus play --follow-clock``: pace a replay on the live bus clock (a sim's), not on the wall.

A replay of commands is open loop: the recorded client waited for each arrival, the recording
cannot. Timed on the wall clock, a sim that runs slower than the replay's pace (a loaded machine:
its real-time factor drops mid-replay) gets each command early, before the motion it follows has
arrived, and refuses it for its start state. With ``--follow-clock`` message *i* goes out once the
live clock (``pickbus/<cell>/clock``, the sim's time) has advanced ``(log_i - log_0) / rate`` since
the first message went out, whatever the sim's pace. Needs a clock on the bus (a sim; a gateway's
cell has none: wall time is its bus clock).
"""

from __future__ import annotations

import threading

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.errors import PickbusError
from pickbus.v1 import common_pb2

__all__ = ["ClockFollower", "NoClockError"]


class NoClockError(PickbusError):
    """``--follow-clock`` and no clock on the bus."""


class ClockFollower:
    """The live bus clock, for deadlines in its time."""

    def __init__(self, node: Node) -> None:
        self._cond = threading.Condition()
        self._now = 0
        self._t0 = 0
        self._sub = node.subscribe(keys.CLOCK, common_pb2.Clock, self._on_clock, queue_size=1)

    def _on_clock(self, c: common_pb2.Clock) -> None:
        with self._cond:
            self._now = int(c.sim_time_ns)
            self._cond.notify_all()

    def wait_first(self, timeout_s: float, stop: threading.Event) -> None:
        """Until the first clock message; NoClockError after ``timeout_s`` wall s without one."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._now > 0 or stop.is_set(), timeout_s):
                raise NoClockError(f"--follow-clock: no clock on {keys.CLOCK.template} within {timeout_s} s "
                                   "(a sim publishes it; a gateway's cell runs on wall time: play without it)")

    def anchor(self) -> None:
        """The first message goes out now: deadlines count from this clock time."""
        with self._cond:
            self._t0 = self._now

    def wait_until(self, offset_ns: int, stop: threading.Event) -> bool:
        """Until the clock is ``offset_ns`` past the anchor; False if ``stop`` was set meanwhile."""
        with self._cond:
            while self._now - self._t0 < offset_ns:
                if stop.is_set():
                    return False
                self._cond.wait(0.05)
        return True

    def close(self) -> None:
        try:
            self._sub.undeclare()
        except Exception:
            pass
