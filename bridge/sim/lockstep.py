"""Lockstep time, the coordinator's side: the sim advances from t to t + dt only when every
participant is done with t (``pickbus sim --clock lockstep``; the participant's side and the
protocol are :mod:`pickbus.bus.lockstep`).

Per physics step the sim publishes what the robot publishes at t (joint state, images, ...). When
the step is *due* it publishes ``LockstepRelease(t)`` naming each participant's latest Done marker,
and waits until every participant of the barrier has a Done marker for t and every query a
participant awaits is held by a participant that answers it later (a blocking gripper action).
A step is due when a participant's deadline has come (``wake_at``), when the sim sent a key a
waiting thread wakes on (``wake_on``), when a participant sent one at the previous tick, when a
participant joins, or at least every ``heartbeat_s`` of sim time. Other steps run without a
barrier: nobody would do anything at them, so skipping them changes nothing but the wall time.

A participant silent for ``grace_s`` wall seconds while the clock waits for it, or whose liveliness
token vanishes, is dropped from the barrier (logged, counted ``lockstep_dropped``, shown in
``pickbus status``); it rejoins with its next marker (a restarted process is a new run). Markers of a
process whose token is gone are ignored until its token is back: a closing process does not rejoin,
and one that outlived a router restart (every token vanished, then came back) does.
The declared participants (``--lockstep-participants``, ``{arm}`` standing for each arm: from the
match graph in ``compose.yaml``) must all join before sim time starts.
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field

import zenoh

from pickbus.bus import keys
from pickbus.bus.lockstep import parse
from pickbus.bus.node import Node
from pickbus.log import kv
from pickbus.v1 import lockstep_pb2

__all__ = ["LockstepCoordinator", "GRACE_S", "HEARTBEAT_S"]

_log = logging.getLogger("pickbus.sim.lockstep")
GRACE_S = 5.0
HEARTBEAT_S = 1.0
#: wall seconds a participant that keeps saying it is computing may hold one tick before it is
#: dropped (a silent one goes after the grace; one that computes is waited for, up to this)
BUSY_GRACE_S = 120.0


@dataclass
class _Member:
    """A participant as the coordinator sees it."""

    name: str
    latest: lockstep_pb2.LockstepDone
    last_heard: float
    in_barrier: bool = False
    dropped: int = 0
    dropped_at: tuple[int, int] = (-1, -1)  # (run, n) of the marker it was dropped at
    busy: list[str] = field(default_factory=list)  # its computing threads (keep-alives)


class LockstepCoordinator:
    """The barrier of one sim (see the module doc)."""

    def __init__(self, node: Node, declared: tuple[str, ...], grace_s: float = GRACE_S,
                 heartbeat_s: float = HEARTBEAT_S, until_ns: int = 0) -> None:
        if not grace_s > 0 or not heartbeat_s > 0:
            raise ValueError(f"lockstep grace and heartbeat must be > 0 s, got {grace_s}, {heartbeat_s}")
        self.node = node
        self.declared = declared
        self.grace_s = float(grace_s)
        #: drops after this tick (the match is over: services are being stopped) are not counted in
        #: :meth:`summary`; 0: all
        self.until_ns = until_ns
        self.heartbeat_ns = int(heartbeat_s * 1e9)
        self._cond = threading.Condition(threading.RLock())
        self._members: dict[str, _Member] = {}
        self._gone: set[str] = set()
        self._release_no = 0
        self._next_ns = 0
        self._next_why = "start"
        #: why each release was due: a participant's deadline, a key the sim or a participant sent
        #: that wakes a waiting thread, the heartbeat, a join (``lockstep summary``: pickbus bench speed)
        self.why: collections.Counter[str] = collections.Counter()
        #: wall seconds the barrier held per why (``lockstep summary``: where the barrier's time goes)
        self.why_s: collections.defaultdict[str, float] = collections.defaultdict(float)
        self._why_now = "start"
        self._t_rel = 0.0   # wall time of the last release's publication
        self._wake_on: set[str] = set()
        self._any = False
        self._matches: dict[tuple[str, str], bool] = {}
        self.releases = 0
        self.steps = 0
        self.tick_ns = 0
        self._holding_for: dict[str, str] = {}
        node.sent_keys = set()
        self._pub = node.publisher(keys.LOCKSTEP_RELEASE, lockstep_pb2.LockstepRelease)
        self._pub_state = node.publisher(keys.LOCKSTEP_STATE, lockstep_pb2.LockstepState)
        self._sub = node.raw_subscribe(keys.LOCKSTEP_DONE.expr(node.cell, service="*"), self._on_done)
        self._alive = node.watch_alive("*", self._on_alive)
        self._state_at = 0.0

    # -- input -----------------------------------------------------------------------------------
    def _on_done(self, data: bytes) -> None:
        d = parse(self.node, lockstep_pb2.LockstepDone, data)
        if d is None:
            return
        with self._cond:
            m = self._members.get(d.participant)
            if m is None:
                self._members[d.participant] = _Member(d.participant, d, time.monotonic())
                _log.info("lockstep: participant joined", extra=kv(participant=d.participant))
            elif d.run != m.latest.run:  # a new process under that name (a restart, a swap's successor)
                _log.info("lockstep: participant restarted", extra=kv(participant=d.participant))
                m.in_barrier = False
                m.latest, m.last_heard = d, time.monotonic()
            elif d.participant in self._gone:
                return  # a late marker of a process whose token is gone (it is closing): no rejoin
            elif d.busy and d.n == m.latest.n:  # a keep-alive: alive, its threads still compute
                m.last_heard = time.monotonic()
                m.busy = list(d.busy)
            elif d.n > m.latest.n:
                m.latest, m.last_heard, m.busy = d, time.monotonic(), []
            self._gone.discard(d.participant)
            self._cond.notify_all()

    def _on_alive(self, service: str, alive: bool) -> None:
        if alive:
            # its token is (back) on the bus: after a router restart every token vanished and comes
            # back, and the process (the same run) is readmitted by its next marker
            with self._cond:
                self._gone.discard(service)
                self._cond.notify_all()
            return
        with self._cond:
            m = self._members.get(service)
            if m is not None and m.in_barrier:
                self._drop(m, "its liveliness token vanished")
            self._gone.add(service)
            self._cond.notify_all()

    def _drop(self, m: _Member, why: str) -> None:
        """(holding the lock) Take ``m`` out of the barrier until its next marker."""
        m.in_barrier = False
        if not self.until_ns or self.tick_ns < self.until_ns:
            m.dropped += 1
        m.dropped_at = (int(m.latest.run), int(m.latest.n))
        self.node.counters.inc("lockstep_dropped")
        _log.warning("lockstep: participant dropped from the barrier",
                     extra=kv(participant=m.name, why=why, tick_ns=self.tick_ns))

    # -- the barrier -------------------------------------------------------------------------------
    def wait_joined(self, stop: threading.Event, timeout_s: float) -> bool:
        """Hold sim time at its start until every declared participant has said it is here."""
        end = time.monotonic() + timeout_s
        with self._cond:
            while not stop.is_set():
                missing = [p for p in self.declared if p not in self._members]
                if not missing:
                    _log.info("lockstep: every participant joined", extra=kv(participants=list(self.declared)))
                    return True
                if time.monotonic() > end:
                    _log.error("lockstep: participants never joined", extra=kv(missing=missing))
                    return False
                self._cond.wait(0.2)
        return False

    def _wakes(self, key: str) -> bool:
        if self._any:
            return True
        for pat in self._wake_on:
            hit = self._matches.get((pat, key))
            if hit is None:
                try:
                    hit = zenoh.KeyExpr(pat).intersects(zenoh.KeyExpr(key))
                except Exception:
                    hit = True
                self._matches[(pat, key)] = hit
            if hit:
                return True
        return False

    @property
    def barrier(self) -> list[str]:
        """The participants in the barrier now (sorted): the clock waits for each of them."""
        with self._cond:
            return sorted(m.name for m in self._members.values() if m.in_barrier)

    @property
    def next_due_ns(self) -> int:
        """The tick the participants' markers of the last release ask for next (a deadline, the
        heartbeat; the next nanosecond when one sent a key that wakes another)."""
        with self._cond:
            return self._next_ns

    def due(self, t_ns: int) -> bool:
        """Whether step ``t_ns`` needs a barrier (call after the step's publications)."""
        sent = self.node.take_sent_keys()   # (a status or camera thread may put meanwhile)
        with self._cond:
            joining = any(not m.in_barrier and m.name not in self._gone and
                          (int(m.latest.run), int(m.latest.n)) != m.dropped_at for m in self._members.values())
            woke = next((k for k in sent if self._wakes(k)), None)
            hit = t_ns >= self._next_ns or joining or woke is not None
            if hit:
                self._why_now = ("join" if joining else self._next_why if t_ns >= self._next_ns else
                                 f"sim sent {woke.rsplit('/', 1)[-1] if woke else ''}")
                self.why[self._why_now] += 1
        self.steps += 1
        return hit

    def release(self, t_ns: int, stop: threading.Event) -> None:
        """Release tick ``t_ns`` and wait until the barrier is done with it (or drops who is silent)."""
        self.open(t_ns)
        self.wait(t_ns, stop)

    def open(self, t_ns: int) -> None:
        """Publish the release of tick ``t_ns`` (then :meth:`wait`). Between the two the sim may do
        what does not depend on the participants' answers: the physics step from t, whose controls
        were set before the release (a command sent at t is taken at the next step)."""
        with self._cond:
            for m in self._members.values():  # joiners and the dropped who spoke again
                if (not m.in_barrier and m.name not in self._gone
                        and (int(m.latest.run), int(m.latest.n)) != m.dropped_at):
                    if m.dropped:
                        _log.info("lockstep: participant rejoined", extra=kv(participant=m.name))
                    m.in_barrier = True
            barrier = [m for m in self._members.values() if m.in_barrier]
            self._release_no += 1
            rel = lockstep_pb2.LockstepRelease(tick_ns=t_ns, release=self._release_no, marks=[
                lockstep_pb2.LockstepMark(participant=m.name, n=m.latest.n, run=m.latest.run) for m in barrier])
            rel.header.stamp_ns = max(1, t_ns)
            self.tick_ns = t_ns
            t_rel = time.monotonic()
            for m in barrier:
                m.last_heard = max(m.last_heard, t_rel)
        self._pub.put(rel)
        self.releases += 1
        self._t_rel = t_rel

    def wait(self, t_ns: int, stop: threading.Event) -> None:
        """Wait until the barrier is done with the opened tick ``t_ns`` (or drops who is silent)."""
        t_rel = self._t_rel
        with self._cond:
            while not stop.is_set():
                waiting = self._waiting_for(t_ns)
                if not waiting:
                    break
                now = time.monotonic()
                for name, why in waiting.items():
                    m = self._members[name]
                    if now - m.last_heard > self.grace_s:
                        self._drop(m, f"silent {now - m.last_heard:.1f} s while the clock waited for it ({why})")
                    elif now - t_rel > BUSY_GRACE_S:
                        self._drop(m, f"computing {now - t_rel:.0f} s on one tick ({', '.join(m.busy) or why})")
                self._holding_for = waiting
                self._publish_state()
                self._cond.wait(0.05)
            self._holding_for = {}
            self.why_s[self._why_now] += time.monotonic() - t_rel
            self._plan_next(t_ns)
        self._publish_state()

    def _waiting_for(self, t_ns: int) -> dict[str, str]:
        """(holding the lock) Barrier members the clock still waits for, with why."""
        barrier = [m for m in self._members.values() if m.in_barrier]
        out = {m.name: "busy at this tick" for m in barrier if m.latest.tick_ns != t_ns}
        held = {q for m in barrier for q in m.latest.holding}
        for m in barrier:
            if m.name not in out:
                missing = [q for q in m.latest.awaiting if q not in held]
                if missing:
                    out[m.name] = f"a reply on its way ({missing[0]})"
        return out

    def _plan_next(self, t_ns: int) -> None:
        """(holding the lock) The next due tick from the markers of tick ``t_ns``."""
        barrier = [m.latest for m in self._members.values() if m.in_barrier]
        self._wake_on = {k for d in barrier for k in d.wake_on}
        self._any = "**" in self._wake_on
        nxt, why = t_ns + self.heartbeat_ns, "heartbeat"
        deadlines = [(d.wake_at_ns, d.participant) for d in barrier if d.wake_at_ns > 0]
        if deadlines:
            at, who = min(deadlines)
            if max(at, t_ns + 1) < nxt:
                nxt, why = max(at, t_ns + 1), f"deadline {who}"
        sender = next((d for d in barrier for k in d.sent if self._wakes(k)), None)
        if sender is not None:
            nxt, why = t_ns + 1, f"sent by {sender.participant}"  # the next step
        self._next_why = why
        self._next_ns = nxt

    # -- state -------------------------------------------------------------------------------------
    def _publish_state(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._state_at < 1.0:
            return
        self._state_at = now
        with self._cond:
            msg = lockstep_pb2.LockstepState(tick_ns=self.tick_ns, releases=self.releases, steps=self.steps,
                                             grace_s=self.grace_s, participants=[
                lockstep_pb2.LockstepParticipant(participant=m.name, in_barrier=m.in_barrier,
                                                 done_tick_ns=m.latest.tick_ns, dropped=m.dropped,
                                                 holding_for=self._holding_for.get(m.name, ""))
                for m in sorted(self._members.values(), key=lambda m: m.name)])
        msg.header.stamp_ns = max(1, self.tick_ns)
        self._pub_state.put(msg)

    def summary(self) -> dict[str, object]:
        with self._cond:
            return {"releases": self.releases, "steps": self.steps, "why": dict(self.why.most_common()),
                    "why_s": {k: round(v, 2) for k, v in sorted(self.why_s.items(), key=lambda kv: -kv[1])},
                    "dropped": {m.name: m.dropped for m in self._members.values() if m.dropped}}
