"""Lockstep time, a participant's side: this process is done with the present, and says so.

With ``PICKBUS_CLOCK=lockstep`` the sim (the coordinator, :mod:`bridge.sim.lockstep`)
advances sim time only when every participant of the match graph is done with the present tick.
A participant (a :class:`~pickbus.bus.node.Node` whose service is listed in
``PICKBUS_LOCKSTEP_PARTICIPANTS``) runs this agent:

1. Subscribers do not hand samples to the service when they arrive: they are decoded and kept
   (:meth:`LockstepAgent.hold`).
2. A ``LockstepRelease`` for tick *t* arrives. The agent waits until it has every participant's
   Done marker the release names (each participant's messages precede its marker: one session,
   one priority, so FIFO), then delivers, in one deterministic order (stamp, key, seq, bytes),
   every kept sample stamped before *t* and the sim's own samples stamped *t*, sets the bus clock
   to *t* and wakes every waiting thread (a new *epoch*).
3. Every registered thread (:meth:`LockstepAgent.register`: the service's logic threads, query
   handlers) re-checks what it waits for. When each one waits again, on the bus clock or on a
   message, having seen this epoch, the process is *settled*: the agent publishes
   ``LockstepDone`` (tick, marker number, its earliest deadline, the keys it waits on, the keys it
   sent, the queries it waits on and holds). A query reply or request that comes later in the
   same tick makes it busy again; settled again, it sends the next marker.

Queries: a thread that queries waits for the reply (``awaiting``); a participant that answers
holds the query (``holding``) from when it starts the handler (only when settled, so the answer
is a function of the tick's state) until it replies. The coordinator advances only when every
awaited query is held by a participant whose handler waits on time (the gripper's blocking
actions): an answered one is on its way back.

Every wait in a participant goes through :meth:`pickbus.bus.clock.BusClock.wait` (the bus clock,
a message, or both); a thread's wall-clock sleep would hold no barrier, so none is used.
Threads that are not registered (Zenoh's, the status heartbeat) are not waited for.
"""

from __future__ import annotations

import logging
import os
import secrets
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable, Sequence, TypeVar

from google.protobuf.message import Message

from pickbus.bus import keys
from pickbus.log import kv
from pickbus.v1 import lockstep_pb2

if TYPE_CHECKING:
    from pickbus.bus.node import Node, Subscriber

__all__ = ["LockstepAgent", "parse", "clock_mode", "participants_from_env", "for_arms", "refuse_lockstep", "next_state_ns",
           "CLOCK_MODES", "ANY", "STATE_HZ"]

_log = logging.getLogger("pickbus.lockstep")

CLOCK_MODES = ("realtime", "lockstep")
#: wake_on entry meaning "any message"
ANY = "**"
#: Hz of sim time of the sim's periodic gripper and motion state under lockstep (besides each
#: change, at once): on the grid k / STATE_HZ s, calling for no barrier step of their own; a wait
#: that reads them as they come waits for the grid's next point too (:func:`next_state_ns`)
STATE_HZ = 10.0
#: wall seconds a release waits for the Done markers it names before delivering anyway
MARK_WAIT_S = 5.0
#: wall seconds between the keep-alives of a participant whose threads compute (a marker with
#: ``busy`` set and its number unchanged): the coordinator drops the silent, not the busy
KEEPALIVE_S = 1.0
#: wall seconds between a participant's join markers until the sim's first release reaches it (the
#: sim holds time at its start until every declared participant has joined: a marker sent before the
#: sim subscribed is lost, and the next one decides how long the start waits)
JOIN_RETRY_S = 0.1


def next_state_ns(now_ns: int) -> int:
    """The first point of the periodic state's grid (:data:`STATE_HZ`) after bus time ``now_ns``."""
    grid = int(round(1e9 / STATE_HZ))
    return (now_ns // grid + 1) * grid


def clock_mode() -> str:
    """``PICKBUS_CLOCK``: ``realtime`` (default) or ``lockstep``; ValueError lists the modes."""
    mode = (os.environ.get("PICKBUS_CLOCK", "") or "realtime").strip().lower()
    if mode not in CLOCK_MODES:
        raise ValueError(f"PICKBUS_CLOCK={mode!r}; valid: {', '.join(CLOCK_MODES)}")
    return mode


def refuse_lockstep(what: str) -> None:
    """Hardware cannot pause time: exit with a clear error when ``PICKBUS_CLOCK=lockstep``."""
    if clock_mode() == "lockstep":
        raise SystemExit(f"{what}: refuses PICKBUS_CLOCK=lockstep: real hardware runs in real time and cannot "
                         f"wait for a barrier; run the cell with PICKBUS_CLOCK=realtime (lockstep is for the sim)")


def for_arms(raw: str, arms: Sequence[str]) -> tuple[str, ...]:
    """Comma-separated service instance names, ``{arm}`` standing for each of ``arms``, in order,
    each once (``"referee,strategy-{arm}"`` -> referee, strategy-red, strategy-blue)."""
    names = (p.strip() for p in raw.split(",") if p.strip())
    return tuple(dict.fromkeys(n.format(arm=a) for n in names for a in arms))


def participants_from_env(arms: tuple[str, ...] = keys.ARMS) -> tuple[str, ...]:
    """``PICKBUS_LOCKSTEP_PARTICIPANTS`` (:func:`for_arms`; compose.yaml declares them once for the
    match graph)."""
    return for_arms(os.environ.get("PICKBUS_LOCKSTEP_PARTICIPANTS", ""), arms)


M = TypeVar("M", bound=Message)


def parse(node: "Node", cls: type[M], data: bytes) -> M | None:
    """A lockstep message from raw bytes, or None (counted ``decode_error``) if it does not parse."""
    try:
        return cls.FromString(data)
    except Exception:
        node.counters.inc("decode_error")
        return None


@dataclass
class _Thread:
    """A registered thread's wait: the epoch it last checked, its deadline and wake-up keys."""

    name: str
    waiting: bool = False
    seen: int = -1
    deadline_ns: int = 0
    on: tuple[str, ...] = ()
    awaiting: str = ""


@dataclass(order=True)
class _Held:
    """A sample kept for delivery, in delivery order."""

    stamp_ns: int
    key: str
    seq: int
    data: bytes
    sub: Any = field(compare=False)
    msg: Any = field(compare=False)
    coordinator: bool = field(compare=False, default=False)


class LockstepAgent:
    """A participant's barrier agent (see the module doc). ``cond`` is the node's one condition."""

    def __init__(self, node: "Node", cond: threading.Condition) -> None:
        self.node = node
        self.name = node.service
        self.cond = cond
        self.epoch = 0
        self._threads: dict[int, _Thread] = {}
        self._held: list[_Held] = []
        self._release: lockstep_pb2.LockstepRelease | None = None
        self._tick_ns = -1
        self._n = 0
        self._said_at = time.monotonic()  # wall time of the last marker or keep-alive sent
        self._dirty = True
        self._sent: set[str] = set()
        self._marks: dict[str, tuple[int, int]] = {}  # participant -> (run, latest Done marker number)
        self.run = secrets.randbits(63)
        self._pending_queries: list[tuple[int, Callable[[], object]]] = []  # (the asker's tick, start)
        self._holding: dict[str, int] = {}  # query id -> handlers in progress
        self._queries = 0
        self._closed = False
        self.releases = 0
        #: PICKBUS_LOCKSTEP_TRACE=FILE: one line per release delivered and marker sent (to compare runs)
        path = os.environ.get("PICKBUS_LOCKSTEP_TRACE", "")
        self._trace = open(f"{path}.{self.name}", "w", encoding="utf-8") if path else None
        self._pub = node.publisher(keys.LOCKSTEP_DONE, lockstep_pb2.LockstepDone, service=self.name)
        self._sub_rel = node.raw_subscribe(keys.LOCKSTEP_RELEASE.expr(node.cell), self._on_release)
        self._sub_done = node.raw_subscribe(keys.LOCKSTEP_DONE.expr(node.cell, service="*"), self._on_done)
        self._thread = threading.Thread(target=self._loop, name=f"{self.name}-lockstep", daemon=True)
        self._thread.start()

    # -- called by the node's endpoints ----------------------------------------------------------
    def hold(self, sub: "Subscriber[Any]", msg: Any, key: str, data: bytes) -> None:
        """Keep a decoded sample until the release that delivers it (a Zenoh thread calls this)."""
        h = getattr(msg, "header", None)
        stamp = int(h.stamp_ns) if h is not None else 0
        seq = int(h.seq) if h is not None else 0
        with self.cond:
            self._held.append(_Held(stamp, key, seq, data, sub, msg, sub.coordinator_origin))

    def sent(self, key: str) -> None:
        """A publisher of this node put on ``key`` (reported in the next marker)."""
        with self.cond:
            self._sent.add(key)

    @property
    def tick_ns(self) -> int:
        """The tick this participant has delivered (-1 before its first release)."""
        return self._tick_ns

    def query_id(self) -> str:
        """A new id for a query this participant sends: ``<name>#<n>@<tick ns>`` (the answerer
        starts it no earlier than at that tick)."""
        with self.cond:
            self._queries += 1
            return f"{self.name}#{self._queries}@{self._tick_ns}"

    def defer_query(self, start: Callable[[], object], qid: str) -> None:
        """A query arrived: start its handler (``start``) once this process is settled at (at least)
        the asker's tick (a query id's ``@tick``; none: at once)."""
        try:
            tick = int(qid.rsplit("@", 1)[1]) if "@" in qid else -1
        except ValueError:
            tick = -1
        with self.cond:
            self._pending_queries.append((tick, start))
            if qid:
                self._holding[qid] = self._holding.get(qid, 0) + 1
            self._dirty = True
            self.cond.notify_all()

    def query_done(self, qid: str) -> None:
        with self.cond:
            if qid in self._holding:
                self._holding[qid] -= 1
                if self._holding[qid] <= 0:
                    del self._holding[qid]
            self._dirty = True
            self.cond.notify_all()

    def wake(self) -> None:
        """Something every waiter must re-check arrived (a query reply): a new epoch."""
        with self.cond:
            self.epoch += 1
            self._dirty = True
            self.cond.notify_all()

    # -- threads ---------------------------------------------------------------------------------
    def register(self, name: str = "") -> None:
        """Count the calling thread: the barrier waits for it whenever it is not waiting."""
        with self.cond:
            self._threads[threading.get_ident()] = _Thread(name or threading.current_thread().name)
            self._dirty = True

    def unregister(self) -> None:
        with self.cond:
            self._threads.pop(threading.get_ident(), None)
            self._dirty = True
            self.cond.notify_all()

    def begin_wait(self, deadline_ns: int, on: tuple[str, ...], awaiting: str = "") -> bool:
        """The calling thread (holding ``cond``) is about to wait; False if it is not registered."""
        th = self._threads.get(threading.get_ident())
        if th is None:
            return False
        th.waiting, th.seen, th.deadline_ns, th.on, th.awaiting = True, self.epoch, deadline_ns, on, awaiting
        self.cond.notify_all()  # the agent may be settled now
        return True

    def end_wait(self) -> None:
        th = self._threads.get(threading.get_ident())
        if th is not None and th.waiting:
            th.waiting = False
            if th.seen != self.epoch:  # woken by something new: it may act, then wait again
                self._dirty = True

    # -- the loop ----------------------------------------------------------------------------------
    def _on_release(self, data: bytes) -> None:
        rel = parse(self.node, lockstep_pb2.LockstepRelease, data)
        if rel is None:
            return
        with self.cond:
            if self._release is None or rel.release > self._release.release:
                self._release = rel
            self.cond.notify_all()

    def _on_done(self, data: bytes) -> None:
        d = parse(self.node, lockstep_pb2.LockstepDone, data)
        if d is None or d.participant == self.name:
            return
        with self.cond:
            run, n = self._marks.get(d.participant, (-1, -1))
            if d.run != run or d.n > n:
                self._marks[d.participant] = (int(d.run), int(d.n))
                if self._release is not None:  # only a release waits for markers
                    self.cond.notify_all()

    def _has_mark(self, m: lockstep_pb2.LockstepMark) -> bool:
        run, n = self._marks.get(m.participant, (-1, -1))
        return run == m.run and n >= m.n

    def _settled(self) -> bool:
        if self._release is not None or self._pending_queries:
            return False
        return all(t.waiting and t.seen == self.epoch for t in self._threads.values())

    def _loop(self) -> None:
        last_join = 0.0
        while True:
            with self.cond:
                while not self._closed:
                    if self._release is not None:
                        break
                    if self._startable() and self._settled_but_queries():
                        break
                    if self._settled() and self._dirty and self._tick_ns >= 0:
                        break
                    if self._tick_ns < 0 and time.monotonic() - last_join >= JOIN_RETRY_S:
                        break
                    if self._keepalive_due():
                        break
                    self.cond.wait(JOIN_RETRY_S if self._tick_ns < 0 else 0.5)
                if self._closed:
                    return
                rel = self._release
            if rel is not None:
                self._deliver(rel)
                continue
            with self.cond:
                if self._tick_ns < 0:
                    last_join = time.monotonic()
                    self._publish_done()
                    continue
                if self._keepalive_due():
                    self._publish_busy()
                    continue
                if self._startable() and self._settled_but_queries():
                    starts = [st for tick, st in self._pending_queries if tick <= self._tick_ns]
                    self._pending_queries = [(tick, st) for tick, st in self._pending_queries if tick > self._tick_ns]
                else:
                    starts = []
                    if self._settled() and self._dirty:
                        self._dirty = False
                        self._publish_done()
            for start in starts:
                start()
            starts.clear()  # a started handler's query must not outlive its reply here

    def _startable(self) -> bool:
        """(holding ``cond``) A query whose asker's tick this process has reached is waiting."""
        return self._tick_ns >= 0 and any(tick <= self._tick_ns for tick, _ in self._pending_queries)

    def _settled_but_queries(self) -> bool:
        return self._release is None and all(t.waiting and t.seen == self.epoch for t in self._threads.values())

    def _deliver(self, rel: lockstep_pb2.LockstepRelease) -> None:
        """Wait for the named markers, then deliver the tick's samples in order and wake everyone."""
        end = time.monotonic() + MARK_WAIT_S
        with self.cond:
            while not self._closed:
                missing = [m.participant for m in rel.marks
                           if m.participant != self.name and not self._has_mark(m)]
                if not missing:
                    break
                left = end - time.monotonic()
                if left <= 0:
                    self.node.counters.inc("lockstep_marks_late")
                    self.node.ratelog.warning("marks", "lockstep: delivering without markers", missing=missing,
                                              tick_ns=rel.tick_ns)
                    break
                self.cond.wait(min(left, 0.1))
            t = int(rel.tick_ns)
            due = [h for h in self._held if h.stamp_ns < t or (h.coordinator and h.stamp_ns <= t)]
            if due:
                self._held = [h for h in self._held if not (h.stamp_ns < t or (h.coordinator and h.stamp_ns <= t))]
                due.sort()
            # the clock first: what a handler publishes while the tick's samples are delivered is
            # stamped t (sent at t: the others take it at their next release, after this one's
            # marker for t), not the previous tick (which a release of t may or may not find held)
            self._tick_ns = t
            self.node.clock.update(t)
            for h in due:
                h.sub.deliver(h.msg, h.key)
            if self._trace is not None:
                self._trace.write(f"R {t} " + " ".join(f"{h.stamp_ns}:{h.key.rsplit('/', 2)[-2:]}:{h.seq}" for h in due
                                                      if "joint_state" not in h.key) + "\n")
            self.releases += 1
            if self._release is rel:
                self._release = None
            self.epoch += 1
            self._dirty = True
            self.cond.notify_all()

    def _publish_done(self) -> None:
        """(holding ``cond``) The marker of the present state."""
        self._n += 1
        self._said_at = time.monotonic()
        deadlines = [t.deadline_ns for t in self._threads.values() if t.waiting and t.deadline_ns > 0]
        on: set[str] = set()
        for t in self._threads.values():
            if t.waiting:
                on.update(t.on)
        msg = lockstep_pb2.LockstepDone(participant=self.name, tick_ns=self._tick_ns, n=self._n, run=self.run,
                                        wake_at_ns=min(deadlines) if deadlines else 0, wake_on=sorted(on),
                                        sent=sorted(self._sent),
                                        awaiting=sorted({t.awaiting for t in self._threads.values()
                                                         if t.waiting and t.awaiting}),
                                        holding=sorted(self._holding))
        self._sent.clear()
        if self._trace is not None:
            self._trace.write(f"D {self._tick_ns} n={self._n} at={msg.wake_at_ns} on={list(msg.wake_on)} "
                              f"sent={list(msg.sent)} aw={list(msg.awaiting)} hold={list(msg.holding)} threads="
                              + ",".join(f"{t.name}:{t.deadline_ns if t.waiting else 'run'}:{'|'.join(t.on)}"
                                         for t in self._threads.values()) + "\n")
            self._trace.flush()
        msg.header.stamp_ns = max(1, self._tick_ns)
        self._pub.put(msg)

    def _keepalive_due(self) -> bool:
        """(holding ``cond``) A thread computes on the present tick, and nothing was said for a while."""
        return (self._tick_ns >= 0 and self._release is None and not self._settled_but_queries()
                and time.monotonic() - self._said_at >= KEEPALIVE_S)

    def _publish_busy(self) -> None:
        """(holding ``cond``) A keep-alive: this participant is alive and its threads still compute
        (its last marker's number, ``busy`` naming the threads that are not waiting)."""
        msg = lockstep_pb2.LockstepDone(participant=self.name, tick_ns=self._tick_ns, n=self._n, run=self.run,
                                        busy=self.busy_threads() or ["(queries)"])
        msg.header.stamp_ns = max(1, self._tick_ns)
        self._said_at = time.monotonic()
        self._pub.put(msg)

    def busy_threads(self) -> list[str]:
        """Names of the registered threads that are not waiting (what holds the clock here)."""
        with self.cond:
            return sorted(t.name for t in self._threads.values() if not t.waiting or t.seen != self.epoch)

    def close(self) -> None:
        with self.cond:
            self._closed = True
            self.cond.notify_all()
        _log.debug("lockstep agent closed", extra=kv(participant=self.name, releases=self.releases))
