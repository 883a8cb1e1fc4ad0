"""Lock-step pacing of the sim to perception: sim time waits while a camera's frames are unprocessed.

With ``--speed max`` the sim runs as fast as the machine goes; on a loaded machine perception then
drops frames and the strategy sees the world late, so a match's score would depend on the load.
``--pace perception`` holds the sim before it renders a team's next camera frame until that team's
perception has published the detections of the previous frame (``perception/<arm>/detections``,
header stamp = the image stamp), waiting at most ``timeout_s`` wall seconds. Pacing of a team starts
with its first detections and pauses after ``MAX_MISSES`` timeouts in a row (perception gone or
rejecting frames) until detections arrive again, so a sim without perception never crawls.

A stop never waits behind a frame: :meth:`PerceptionPacer.interrupt` (the sim calls it when an arm
is told to stop: a ``stop`` command, its lease holder gone) lets the frame being held go at once, so
the loop runs the brake on its next control step instead of up to ``timeout_s`` later, and pauses
pacing until detections come again (a cut link takes perception and the strategy away together:
each of the next frames would otherwise wait out its timeout, and the brake with it).

Counters (the sim's status): ``pace_waits`` (frames that had to wait), ``pace_timeouts``,
``pace_interrupts`` (waits cut short by a stop).
"""

from __future__ import annotations

import threading
import time
from typing import Callable

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.v1 import perception_pb2

__all__ = ["PerceptionPacer", "MAX_MISSES", "PACE_MODES"]

#: Timeouts in a row after which a team is no longer waited for (until its detections come back).
MAX_MISSES = 3
PACE_MODES = ("none", "perception")


class PerceptionPacer:
    """Per team: the stamp (ns) of the last camera frame sent and of the last detections seen."""

    def __init__(self, node: Node, teams: tuple[str, ...], timeout_s: float = 0.25) -> None:
        if not timeout_s > 0:
            raise ValueError(f"pace timeout must be > 0 s, got {timeout_s}")
        self.node = node
        self.timeout_s = float(timeout_s)
        self._cond = threading.Condition()
        self._det_ns = {t: -1 for t in teams}
        self._sent_ns: dict[str, int | None] = {t: None for t in teams}
        self._active = {t: False for t in teams}
        self._misses = {t: 0 for t in teams}
        self._interrupts = 0
        for t in teams:
            node.subscribe(keys.DETECTIONS, perception_pb2.BlockDetections,
                           self._callback(t), arm=t)

    def _callback(self, team: str) -> Callable[[perception_pb2.BlockDetections], None]:
        return lambda m: self._on_detections(team, m)

    def _on_detections(self, team: str, msg: perception_pb2.BlockDetections) -> None:
        with self._cond:
            self._det_ns[team] = max(self._det_ns[team], int(msg.header.stamp_ns))
            self._active[team] = True
            self._misses[team] = 0
            self._cond.notify_all()

    def before_frame(self, team: str, stop: threading.Event) -> bool:
        """Block until ``team``'s previous frame is processed (or the timeout); True if it waited."""
        with self._cond:
            sent = self._sent_ns[team]
            if sent is None or not self._active[team] or self._det_ns[team] >= sent:
                return False
            self.node.counters.inc("pace_waits")
            deadline = time.monotonic() + self.timeout_s
            interrupts = self._interrupts
            while self._det_ns[team] < sent and not stop.is_set():
                if self._interrupts != interrupts:
                    self.node.counters.inc("pace_interrupts")
                    break
                left = deadline - time.monotonic()
                if left <= 0:
                    self.node.counters.inc("pace_timeouts")
                    self._misses[team] += 1
                    if self._misses[team] >= MAX_MISSES:
                        self._active[team] = False
                    break
                self._cond.wait(min(left, 0.01))
            return True

    def wait_pacing(self, team: str, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` wall seconds until ``team``'s frames are paced (its detections
        came); whether they are."""
        with self._cond:
            return self._cond.wait_for(lambda: self._active[team], timeout_s)

    def pacing(self, team: str) -> bool:
        """Whether ``team``'s frames wait for its detections now (from its first ones, until a pause)."""
        with self._cond:
            return self._active[team]

    def interrupt(self) -> None:
        """An arm must stop: the frame being held (if any) goes now, so the brake runs next step, and
        pacing pauses for every team until its next detections (a cut link holds them all)."""
        with self._cond:
            self._interrupts += 1
            for t in self._active:
                self._active[t] = False
            self._cond.notify_all()

    def frame_sent(self, team: str, stamp_ns: int) -> None:
        with self._cond:
            self._sent_ns[team] = int(stamp_ns)
