"""A strategy's state on the bus: the match window it plays in, and the StrategyState it publishes.

:class:`StatePublisher` publishes :func:`build_state` of the match model (:mod:`.model`) on
``pickbus/<cell>/strategy/<team>/state`` (key STRATEGY_STATE): at once on every state change (a
transition, a block placed) and at least once a second otherwise (latched: a late subscriber has it
within a second; the recorder keeps it). Layout of ``camera_correction``: the 6 values ``theta`` of
:class:`.calibration.CameraCorrection` (tx, ty, tz m; rx, ry, rz rad, camera frame); its counters
carry ``calibrated`` (0/1), ``static_placed``, ``dynamic_placed``, ``grasp_failures``,
``recoveries`` and ``attempts.<block>``. :func:`read_state` finds a predecessor's (the launcher's
latch, else the next publication) and :func:`restore` seeds a model from it.

:class:`MatchWindow` is the match's start and length from the referee's latched MatchStart (key
MATCH_START); without one, sim t = 0 is the start and ``--duration`` the length.
"""

from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.log import kv
from pickbus.v1 import common_pb2, match_pb2

from .model import MatchModel
from .stacking import PlacedBlock

__all__ = ["MatchWindow", "StatePublisher", "build_state", "read_state", "restore"]

_log = logging.getLogger("pickbus.strategy.state")


class MatchWindow:
    """The match's start (bus s) and length (s): the latest MatchStart, else (0, ``duration_s``)."""

    def __init__(self, node: Node, duration_s: float) -> None:
        self.start_s = 0.0
        self.duration_s = float(duration_s)
        self.seen = threading.Event()
        self._sub = node.subscribe(keys.MATCH_START, match_pb2.MatchStart, self._on, queue_size=1)

    def _on(self, m: match_pb2.MatchStart) -> None:
        if not (math.isfinite(m.duration_s) and 0.0 < m.duration_s < 1e6 and m.start_ns >= 0):
            return  # a bad message: keep what we have
        self.start_s = m.start_ns * 1e-9
        self.duration_s = float(m.duration_s)
        self.seen.set()

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` wall s for a MatchStart; whether one came."""
        return self.seen.wait(timeout_s)

    @property
    def end_s(self) -> float:
        """Bus time (s) at which the match ends."""
        return self.start_s + self.duration_s


def build_state(m: MatchModel) -> match_pb2.StrategyState:
    """The strategy's state as the message of the module doc."""
    st = m.stack
    msg = match_pb2.StrategyState(team=m.team, policy=m.policy.name, phase=m.state.value,
                                  stack_count=st.count, stack_top_z=st.top_z(), holding=m.held is not None)
    if st.blocks:
        top = st.blocks[-1]
        msg.stack_top.position.x, msg.stack_top.position.y = float(top.xy[0]), float(top.xy[1])
        msg.stack_top.position.z = top.top_z - 0.5 * m.geo.edge
        msg.stack_top.orientation.w = math.cos(0.5 * top.yaw)
        msg.stack_top.orientation.z = math.sin(0.5 * top.yaw)
    msg.static_done.extend(sorted(m.static_done))
    msg.camera_correction.extend(float(v) for v in m.corr.theta)
    s = m.stats
    counts = {"calibrated": int(m.corr.calibrated), "static_placed": s.static_placed,
              "dynamic_placed": s.dynamic_placed, "grasp_failures": s.grasp_failures, "recoveries": s.recoveries,
              **{f"attempts.{n}": k for n, k in m.attempts.items() if not n.startswith("_")}}
    msg.counters.extend(common_pb2.Counter(name=k, value=int(v)) for k, v in sorted(counts.items()))
    return msg


class StatePublisher:
    """Publishes :func:`build_state` on change and at least every ``period_s`` wall s (thread)."""

    def __init__(self, node: Node, model: MatchModel, period_s: float = 1.0) -> None:
        self.model = model
        self._node = node
        self.period_s = period_s
        self._pub = node.publisher(keys.STRATEGY_STATE, match_pb2.StrategyState, arm=model.team)
        self._kick = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="strategy-state", daemon=True)

    def start(self) -> "StatePublisher":
        self._thread.start()
        return self

    def changed(self) -> None:
        """Publish now (the state changed)."""
        self._kick.set()

    def _loop(self) -> None:
        last = b""
        last_t = 0.0
        while not self._stop.is_set():
            self._kick.wait(0.2)
            self._kick.clear()
            try:
                msg = build_state(self.model)
                body = msg.SerializeToString()
                if body != last or time.monotonic() - last_t >= self.period_s:
                    self._pub.put(msg)
                    last, last_t = body, time.monotonic()
            except Exception as exc:  # a state read mid-update or a closing session: next tick
                self._node.ratelog.warning("state", "strategy state publish failed", error=repr(exc))

    def close(self) -> None:
        self._stop.set()
        self._kick.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)


def _usable(m: match_pb2.StrategyState, node: Node, team: str) -> bool:
    """Of this team and this match (stamped no later than now on the bus clock)."""
    return m.team == team and m.header.stamp_ns <= node.clock.now_ns() + 10**9


def read_state(node: Node, team: str, timeout_s: float) -> match_pb2.StrategyState | None:
    """The latched StrategyState of ``team``: from the launcher's latch (a get, answered while no
    strategy runs, :mod:`pickbus.launch.latch`), else the next publication within ``timeout_s`` wall
    s; None when there is none (or it is not this match's)."""
    expr = keys.STRATEGY_STATE.expr(node.cell, team)
    try:
        for reply in node.session.get(expr, timeout=min(timeout_s, 2.0)):
            if reply.ok is None:
                continue
            m = match_pb2.StrategyState()
            try:
                m.ParseFromString(reply.ok.payload.to_bytes())
            except Exception:  # a bad payload: no state rather than a crash
                node.counters.inc("state_bad")
                continue
            if _usable(m, node, team):
                return m
    except Exception as exc:  # no latch on the bus (a strategy run on its own): listen instead
        _log.info("no latched state by get", extra=kv(error=repr(exc)))
    sub = node.subscribe(keys.STRATEGY_STATE, match_pb2.StrategyState, arm=team, queue_size=1)
    try:
        return sub.wait_latest(timeout_s, lambda m: _usable(m, node, team))
    except BusTimeout:
        return None
    finally:
        sub.undeclare()


def restore(model: MatchModel, msg: match_pb2.StrategyState) -> None:
    """Seed ``model`` from a predecessor's state (checked by observation afterwards: :mod:`.resume`)."""
    counts = {c.name: int(c.value) for c in msg.counters}
    edge = model.geo.edge
    stack = model.stack
    n = int(msg.stack_count)
    if 0 < n <= 20 and math.isfinite(msg.stack_top_z):
        xy = np.array([msg.stack_top.position.x, msg.stack_top.position.y])
        q = msg.stack_top.orientation
        yaw = 2.0 * math.atan2(q.z, q.w) if (q.w or q.z) else 0.0
        if np.all(np.isfinite(xy)) and float(np.linalg.norm(xy - stack.site[:2])) < 0.15:
            stack.goal_top_z = float(msg.stack_top_z) - n * edge
            stack.goal_measured = True
            stack.blocks = [PlacedBlock(f"level{k}?", "static", xy.copy(), stack.goal_top_z + k * edge, yaw)
                            for k in range(1, n + 1)]
            model.placed_names |= {b.name for b in stack.blocks}
    model.static_done |= set(msg.static_done) & model.static_names()
    cc = list(msg.camera_correction)
    if len(cc) == 6 and counts.get("calibrated") and all(map(math.isfinite, cc)):
        model.corr.theta = np.array(cc, float)
        model.corr.calibrated = True
    model.stats.static_placed = counts.get("static_placed", 0)
    model.stats.dynamic_placed = counts.get("dynamic_placed", 0)
    model.stats.grasp_failures = counts.get("grasp_failures", 0)
    for k, v in counts.items():
        if k.startswith("attempts."):
            model.attempts[k.split(".", 1)[1]] = v
