"""A strategy's state on the bus, and a successor that starts mid-match from it or from observation.

:class:`StatePublisher` publishes :class:`StrategyState` on ``pickbus/<cell>/strategy/<team>/state``
(key STRATEGY_STATE): at once on every state change (a transition, a block placed) and at least once
a second otherwise (latched: a late subscriber has it within a second; the recorder keeps it).
Layout of ``camera_correction``: the 6 values ``theta`` of :class:`.calibration.CameraCorrection`
(tx, ty, tz m; rx, ry, rz rad, camera frame); its counters carry ``calibrated`` (0/1),
``static_placed``, ``dynamic_placed``, ``grasp_failures``, ``recoveries`` and ``attempts.<block>``.

:class:`MatchWindow` is the match's start and length from the referee's latched MatchStart (key
MATCH_START); without one, sim t = 0 is the start and ``--duration`` the length, as before.

:func:`resume` is the RESUME state of a strategy that starts mid-match (a restart or a swap):

1. the predecessor's StrategyState, when one of this team is on the bus (the launcher's latch keeps
   it while no strategy runs), seeds the model: stack height and top pose, static blocks taken, the
   camera correction, the counters;
2. the gripper says whether a block is held (a block in the hand is placed first, recentred since
   its offset in the hand is unknown);
3. brake, then lift the hand straight up: 6 cm, and with a block in the hand at least 15 cm above
   the believed stack top (it may have been stopped just above it);
4. without a seed the stack is measured from high above the goal platform (the camera above the
   stack); with the hand free, then the close check of :func:`.rebuild.check_stack` (MEASURE_TOP's),
   which adopts a stack higher than believed and notices a toppled one (with a block in the hand,
   MEASURE_TOP does it right after that block is placed);
5. with the hand free, the static platform is looked at: the static blocks not seen there are done.

Without a StrategyState (a crash before the first publish, no launcher) steps 2-5 rebuild what the
match needs from observation; the camera correction is then the nominal mounting when the stack is
not empty (exact in an unperturbed cell, a few mm off with ``--perturb``), and calibrated on the
first block by the normal CALIBRATE step when it is.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import TYPE_CHECKING

import numpy as np

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.log import kv
from pickbus.v1 import common_pb2, match_pb2

from .motion import MotionFailed
from .rebuild import _corrected, check_stack
from .stacking import HeldBlock, PlacedBlock, look_at
from .states import State
from .static import spot_static

if TYPE_CHECKING:
    from .match_fsm import MatchFsm

__all__ = ["MatchWindow", "StatePublisher", "build_state", "read_state", "restore", "resume", "RESUME_AFTER_S"]

_log = logging.getLogger("pickbus.strategy.resume")

#: A strategy that starts later than this (bus s) after the match start resumes (RESUME) instead of
#: playing from INIT: the match has been going on without it.
RESUME_AFTER_S = 2.0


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


def build_state(fsm: "MatchFsm") -> match_pb2.StrategyState:
    """The strategy's state as the message of the module doc."""
    st = fsm.stack
    msg = match_pb2.StrategyState(team=fsm.team, policy=fsm.policy.name, phase=fsm.state.value,
                                  stack_count=st.count, stack_top_z=st.top_z(), holding=fsm.held is not None)
    if st.blocks:
        top = st.blocks[-1]
        msg.stack_top.position.x, msg.stack_top.position.y = float(top.xy[0]), float(top.xy[1])
        msg.stack_top.position.z = top.top_z - 0.5 * fsm.geo.edge
        msg.stack_top.orientation.w = math.cos(0.5 * top.yaw)
        msg.stack_top.orientation.z = math.sin(0.5 * top.yaw)
    msg.static_done.extend(sorted(fsm.static_done))
    msg.camera_correction.extend(float(v) for v in fsm.corr.theta)
    s = fsm.stats
    counts = {"calibrated": int(fsm.corr.calibrated), "static_placed": s.static_placed,
              "dynamic_placed": s.dynamic_placed, "grasp_failures": s.grasp_failures, "recoveries": s.recoveries,
              **{f"attempts.{n}": k for n, k in fsm.attempts.items() if not n.startswith("_")}}
    msg.counters.extend(common_pb2.Counter(name=k, value=int(v)) for k, v in sorted(counts.items()))
    return msg


class StatePublisher:
    """Publishes :func:`build_state` on change and at least every ``period_s`` wall s (thread)."""

    def __init__(self, node: Node, fsm: "MatchFsm", period_s: float = 1.0) -> None:
        self.fsm = fsm
        self.period_s = period_s
        self._pub = node.publisher(keys.STRATEGY_STATE, match_pb2.StrategyState, arm=fsm.team)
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
                msg = build_state(self.fsm)
                body = msg.SerializeToString()
                if body != last or time.monotonic() - last_t >= self.period_s:
                    self._pub.put(msg)
                    last, last_t = body, time.monotonic()
            except Exception as exc:  # a state read mid-update or a closing session: next tick
                self.fsm.node.ratelog.warning("state", "strategy state publish failed", error=repr(exc))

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


def restore(fsm: "MatchFsm", m: match_pb2.StrategyState) -> None:
    """Seed ``fsm`` from a predecessor's state (checked by observation afterwards in :func:`resume`)."""
    counts = {c.name: int(c.value) for c in m.counters}
    edge = fsm.geo.edge
    n = int(m.stack_count)
    if 0 < n <= 20 and math.isfinite(m.stack_top_z):
        xy = np.array([m.stack_top.position.x, m.stack_top.position.y])
        q = m.stack_top.orientation
        yaw = 2.0 * math.atan2(q.z, q.w) if (q.w or q.z) else 0.0
        if np.all(np.isfinite(xy)) and float(np.linalg.norm(xy - fsm.stack.site[:2])) < 0.15:
            fsm.stack.goal_top_z = float(m.stack_top_z) - n * edge
            fsm.stack.goal_measured = True
            fsm.stack.blocks = [PlacedBlock(f"level{k}?", "static", xy.copy(), fsm.stack.goal_top_z + k * edge, yaw)
                                for k in range(1, n + 1)]
            fsm.placed_names |= {b.name for b in fsm.stack.blocks}
    prefix = f"static_{fsm.team}_"
    fsm.static_done |= {s for s in m.static_done if s.startswith(prefix)}
    if len(m.camera_correction) == 6 and counts.get("calibrated") and all(map(math.isfinite, m.camera_correction)):
        fsm.corr.theta = np.array(list(m.camera_correction), float)
        fsm.corr.calibrated = True
    fsm.stats.static_placed = counts.get("static_placed", 0)
    fsm.stats.dynamic_placed = counts.get("dynamic_placed", 0)
    fsm.stats.grasp_failures = counts.get("grasp_failures", 0)
    for k, v in counts.items():
        if k.startswith("attempts."):
            fsm.attempts[k.split(".", 1)[1]] = v


def _lift(fsm: "MatchFsm", holding: bool) -> None:
    """Brake, then straight up (never a free joint move: the arm stopped wherever it was): 6 cm, and
    with a block in the hand at least 15 cm above the believed stack top, clear of it."""
    fsm.motion.halt()
    try:
        T = fsm.motion.tcp()
        up = T.copy()
        z = float(T[2, 3]) + 0.06
        if holding and float(np.linalg.norm(T[:2, 3] - fsm.stack.top_xy())) < 0.15:
            z = max(z, fsm.stack.top_z() + 0.15)
        up[2, 3] = min(0.75, z)
        fsm.motion.line(up, velocity_scale=0.4, max_speed=0.1)
    except MotionFailed as exc:
        fsm.node.counters.inc("resume_no_lift")
        _log.warning("could not lift on resume", extra=kv(error=str(exc)))


def _stack_from_high(fsm: "MatchFsm") -> int:
    """Blocks standing on the goal platform seen from high above it (a model without a seed): the
    highest block seen within 5 cm of the stack axis gives the level (a far look's depth is a few
    mm off, so no flatness or level tolerance is asked of it); the close check then confirms it."""
    g = fsm.geo.goal_xyz
    edge = fsm.geo.edge
    axis = fsm.stack.site[:2]
    for dist in (0.5, 0.42, 0.36):
        views = _corrected(look_at(fsm.motion, fsm.perceiver, fsm.geo, g[:2], float(g[2]), dist), fsm.corr)
        top_ok = float(g[2]) + dist - 0.1  # not the block in the hand, just below the camera
        near = [(float(p[2]), n, p) for n, (p, _R) in views.items()
                if float(np.linalg.norm(p[:2] - axis)) < 0.05 and float(p[2]) < top_ok]
        if not near:
            continue
        z, name, p = max(near, key=lambda v: v[0])
        level = int(round((z - fsm.stack.goal_top_z) / edge + 0.5))
        if level < 1:
            continue
        xy = p[:2].copy()
        fsm.stack.blocks = [PlacedBlock(name if k == level else f"level{k}?", "static", xy,
                                        fsm.stack.goal_top_z + k * edge, 0.0) for k in range(1, level + 1)]
        fsm.placed_names |= {b.name for b in fsm.stack.blocks}
        fsm.node.counters.inc("resume_stack_seen_high")
        return level
    return 0


def resume(fsm: "MatchFsm") -> tuple[State, str]:
    """The RESUME state (see the module doc): the next state and why."""
    fsm.node.counters.inc("resumed")
    seeded = fsm.prior is not None
    if fsm.prior is not None:
        restore(fsm, fsm.prior)
    holding = fsm.motion.holding()
    _lift(fsm, holding)
    if holding:
        fsm.held = HeldBlock("held?", "dynamic", np.zeros(3), centred=False)
    high = None if seeded else _stack_from_high(fsm)
    verdict = "seeded" if seeded else "seen from high"
    chk = None
    if not holding:  # with a block in the hand, the close look waits for MEASURE_TOP after placing it
        chk = check_stack(fsm.motion, fsm.perceiver, fsm.geo, fsm.stack, fsm.corr)
        verdict = chk.verdict
        if chk.verdict == "toppled":
            fsm.fallen = chk.fallen
    if not fsm.corr.calibrated and fsm.stack.count > 0:
        # nothing to read the correction back from and no empty platform to calibrate on: the
        # nominal mounting (exact in an unperturbed cell; a few mm off with --perturb)
        fsm.corr.calibrated = True
        fsm.node.counters.inc("resume_nominal_camera")
    if not holding:
        gave_up = {n for n, k in fsm.attempts.items() if k >= fsm.max_attempts}
        try:
            seen = {t.name for t in spot_static(fsm.motion, fsm.perceiver, fsm.geo, fsm.corr, set())}
            fsm.static_done |= {f"static_{fsm.team}_{i}" for i in range(4)} - seen - gave_up
        except MotionFailed as exc:
            _log.warning("static platform not looked at on resume", extra=kv(error=str(exc)))
    why = (f"resumed at t={fsm.now():.1f} s ({'from the predecessor state' if seeded else 'from observation'}): "
           f"stack {fsm.stack.count} ({verdict}{'' if high is None else f', {high} seen from high'}), "
           f"static left {4 - len(fsm.static_done)}, holding {holding}, calibrated {fsm.corr.calibrated}")
    _log.info("resume", extra=kv(event="resume", seeded=seeded, stack=fsm.stack.count, verdict=verdict,
                                 static_done=sorted(fsm.static_done), holding=holding, t=round(fsm.now(), 2)))
    if fsm.held is not None:
        return State.PLACE, why + "; the held block first"
    if chk is not None and chk.verdict == "toppled" and chk.fallen:
        return State.REBUILD, why
    return fsm._after_stack()[0], why
