"""An observer on one match's bus for fault tests and the faults bench: the arm's joint limits and
speed (a window while the strategy is gone: is the arm braked and held?), every service's
liveliness token and status (DEGRADED reports, a successor's RUNNING status from a new pid), and
the score (the match time). Thread-safe: the bus callbacks write, the caller reads."""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from typing import Callable

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.kin.panda import PandaModel
from pickbus.v1 import common_pb2, match_pb2, robot_pb2

__all__ = ["Observer", "TEAM"]

TEAM = "blue"  #: the arm the observer watches (the faults' matches play blue alone)


@dataclass
class _Status:
    state: int
    pid: int
    wall: float


class Observer:
    """Watches one match on the bus: joint limits, arm speed, tokens, statuses, score (thread-safe)."""

    def __init__(self, cell: str, endpoint: str) -> None:
        self.node = Node(f"faultbench-{os.getpid()}", BusConfig(cell=cell, connect=(endpoint,)))
        m = PandaModel()
        self.lo, self.hi = list(m.lower), list(m.upper)
        self._lock = threading.Lock()
        self.limit_violations = 0
        self.max_speed_window: float | None = None  #: max joint speed while a window is open
        self._window = False
        self._window_until_alive = ""  #: the window closes when this service's token comes back
        self._window_from_ns = 0  #: joint states stamped before this (bus ns) do not count
        self._joint_ns = 0
        self._window_gone = False
        self.alive: dict[str, bool] = {}
        self.alive_changes: list[tuple[float, str, bool]] = []
        self.status: dict[str, _Status] = {}
        self.degraded: list[tuple[float, str]] = []
        self.score = self.node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=1)
        self.node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, self._on_joints, arm=TEAM, queue_size=1)
        self.node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, self._on_status, service="*",
                            queue_size=1)
        self._tok = self.node.watch_alive("*", self._on_alive)

    def _on_joints(self, m: robot_pb2.JointState) -> None:
        q = list(m.position)
        bad = any(not math.isfinite(v) or v < lo - 1e-3 or v > hi + 1e-3 for v, lo, hi in zip(q, self.lo, self.hi))
        sp = max((abs(v) for v in m.velocity), default=0.0)
        with self._lock:
            self._joint_ns = m.header.stamp_ns
            if bad:
                self.limit_violations += 1
            if self._window and m.header.stamp_ns >= self._window_from_ns:
                self.max_speed_window = max(self.max_speed_window or 0.0, sp)

    def _on_status(self, m: common_pb2.ServiceStatus) -> None:
        now = time.monotonic()
        with self._lock:
            self.status[m.service] = _Status(m.state, m.pid, now)
            if m.state == common_pb2.ServiceStatus.DEGRADED:
                self.degraded.append((now, m.service))

    def _on_alive(self, name: str, up: bool) -> None:
        with self._lock:
            self.alive[name] = up
            self.alive_changes.append((time.monotonic(), name, up))
            if name == self._window_until_alive:
                if not up:
                    self._window_gone = True
                elif self._window_gone:  # the successor's token: it may move the arm from now on
                    self._window = False

    def speed_window(self, on: bool, until_alive: str = "", after_bus_s: float = 0.0) -> None:
        """Open (``on``) or close the window of :attr:`max_speed_window`, counting joint states from
        ``after_bus_s`` bus s on (the time to brake); an open one closes by itself when
        ``until_alive``'s token appears (a successor that may move the arm)."""
        with self._lock:
            self._window_from_ns = self._joint_ns + int(after_bus_s * 1e9)
            self._window = on
            self._window_gone = False
            self._window_until_alive = until_alive if on else ""
            if on:
                self.max_speed_window = None

    def match_time(self) -> float:
        m = self.score.latest()
        return float(m.match_time_s) if m is not None else 0.0

    def wait_time(self, t_s: float, alive: Callable[[], bool]) -> bool:
        """Wait until the match time reaches ``t_s`` (False: the match ended first)."""
        while alive():
            if self.match_time() >= t_s:
                return True
            try:
                self.score.recv(timeout_s=1.0)
            except BusTimeout:
                pass
        return False

    def wait_back(self, name: str, old_pid: int, since: float, timeout_s: float) -> float | None:
        """Wall s from ``since`` until ``name`` is alive with a RUNNING status from a pid other than
        ``old_pid`` (0: any pid, a status newer than ``since``); None if not within ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                st = self.status.get(name)
                up = self.alive.get(name, False)
            if up and st is not None and st.state == common_pb2.ServiceStatus.RUNNING and st.wall > since \
                    and (old_pid == 0 or st.pid != old_pid):
                return st.wall - since
            time.sleep(0.1)
        return None

    def window_max_speed(self) -> float | None:
        """The maximum joint speed seen in the current (or last) speed window (None: no sample)."""
        with self._lock:
            return self.max_speed_window

    def all_alive(self, names: set[str] | list[str]) -> bool:
        """Whether every service of ``names`` has a liveliness token now."""
        with self._lock:
            return all(self.alive.get(n, False) for n in names)

    def degraded_between(self, t0: float, t1: float, exclude: str) -> list[str]:
        with self._lock:
            return sorted({s for t, s in self.degraded if t0 <= t <= t1 and s != exclude})

    def close(self) -> None:
        self.node.close()
