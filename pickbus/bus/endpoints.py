"""The typed endpoints of a :class:`~pickbus.bus.node.Node`: publisher, subscriber, queryable.

Each is declared from a row of the key table (:mod:`pickbus.bus.keys`): :func:`check_row` refuses
an endpoint the row does not describe (direction or message type), naming both types and the key.
Publishers map the row's traffic class to a Zenoh priority and express flag (:func:`zenoh_qos`);
subscriber callbacks only decode and enqueue or call a short handler, a bad sample dropped with a
rate-limited log line and a counter; a queryable answers on a worker pool when its handler blocks.
Under lockstep time a subscriber's samples are held by the node's barrier agent until the release
that delivers them (:mod:`pickbus.bus.lockstep`).
"""

from __future__ import annotations

import collections
import concurrent.futures
import os
import threading
import time
from typing import TYPE_CHECKING, Any, Callable, Generic, Iterable, Protocol, TypeVar

import zenoh
from google.protobuf.message import Message

from pickbus.bus import keys
from pickbus.bus.codec import DecodeFailure, decode, encoding_for
from pickbus.bus.keys import KeySpec
from pickbus.bus.lockstep import clock_mode
from pickbus.bus.wire import type_name
from pickbus.errors import BusTimeout, KeyTypeError
from pickbus.v1 import common_pb2

if TYPE_CHECKING:
    from pickbus.bus.node import Node

__all__ = ["Publisher", "Subscriber", "Queryable", "check_row", "zenoh_qos", "drops_when_congested", "DROP_CLASSES",
           "undeclare_all"]

M = TypeVar("M", bound=Message)
Req = TypeVar("Req", bound=Message)
Resp = TypeVar("Resp", bound=Message)


def check_row(spec: KeySpec, key_expr: str, kinds: tuple[str, ...], *types: tuple[str, type[Message]]) -> None:
    """Refuse an endpoint the row does not describe: wrong direction kind or wrong message type."""
    if spec.kind not in kinds:
        raise KeyTypeError(f"key {spec.name!r} ({key_expr}) is a {spec.kind} key; this endpoint needs "
                           f"{' or '.join(kinds)}")
    for want, cls in types:
        got = type_name(cls)
        if got != want:
            raise KeyTypeError(f"key {spec.name!r} ({key_expr}) carries {want}, not {got}")


#: Zenoh priority and express flag of each traffic class of the key table (:data:`pickbus.bus.keys.QOS`).
#: ``PICKBUS_QOS=off`` in a process's environment publishes everything at the default priority,
#: batched (what ``pickbus bench scale`` compares against).
_ZENOH_QOS = {
    "control": (zenoh.Priority.INTERACTIVE_HIGH, True),
    "sensor": (zenoh.Priority.DATA_HIGH, False),
    "data": (zenoh.Priority.DATA, False),
    "bulk": (zenoh.Priority.DATA_LOW, False),
}


def _classes_apply() -> bool:
    """The traffic classes act: in realtime, unless ``PICKBUS_QOS=off``. Under lockstep every key is
    one class (see :func:`zenoh_qos`)."""
    return (os.environ.get("PICKBUS_QOS", "on").lower() not in ("off", "0", "false", "no")
            and clock_mode() != "lockstep")


def zenoh_qos(qos: str) -> tuple[zenoh.Priority, bool]:
    """(priority, express) of a traffic class; ValueError lists the classes."""
    if not _classes_apply():
        # lockstep: one priority, batched in order, so a participant's messages reach each receiver
        # before its Done marker (the barrier's FIFO argument, pickbus.bus.lockstep)
        return zenoh.Priority.DATA, False
    try:
        return _ZENOH_QOS[qos]
    except KeyError:
        raise ValueError(f"unknown qos {qos!r}; valid: {', '.join(_ZENOH_QOS)}") from None


#: traffic classes whose samples a congested link drops (the newest come anyway) rather than hold
#: the publisher and every router on the way (``BLOCK`` there holds a router's forwarding, commands
#: and results included, behind the frames a slow link cannot carry)
DROP_CLASSES = ("bulk",)


def drops_when_congested(qos: str) -> bool:
    """Whether a publisher of traffic class ``qos`` uses ``CongestionControl.DROP``: the
    :data:`DROP_CLASSES`, in realtime with the traffic classes on (``PICKBUS_QOS``). Under lockstep
    every sample is kept (the barrier counts on each one arriving, and the bus is loopback)."""
    return qos in DROP_CLASSES and _classes_apply()


class Publisher(Generic[M]):
    """Publishes messages of one type on one key, stamping their ``header`` if they have one."""

    def __init__(self, node: "Node", key_expr: str, cls: type[M], *, drop_when_congested: bool,
                 qos: str = "data") -> None:
        self.key = key_expr
        self.cls = cls
        self._node = node
        self._seq = 0
        self._lock = threading.Lock()
        cc = (zenoh.CongestionControl.DROP if drop_when_congested or drops_when_congested(qos)
              else zenoh.CongestionControl.BLOCK)
        priority, express = zenoh_qos(qos)
        self._pub = node.session.declare_publisher(key_expr, encoding=encoding_for(cls), congestion_control=cc,
                                                   priority=priority, express=express)
        self._has_header = "header" in cls.DESCRIPTOR.fields_by_name
        self._tracked = not key_expr.startswith(f"{keys.ROOT}/{node.cell}/lockstep/")

    def put(self, msg: M, *, frame_id: str | None = None, wake: bool = True) -> int:
        """Publish ``msg``; returns its sequence number. A header's ``stamp_ns`` left 0 gets bus time.

        ``wake=False``, under lockstep: this sample calls for no barrier step of its own (a periodic
        one that says nothing new: what a wait on it waits for goes out again at once, with
        ``wake``); receivers take it at the next step. No effect in realtime."""
        if not isinstance(msg, self.cls):
            raise KeyTypeError(f"{self.key} carries {type_name(self.cls)}, not {type(msg).__name__}")
        with self._lock:
            self._seq += 1
            seq = self._seq
            if self._has_header:
                h: common_pb2.Header = getattr(msg, "header")
                h.seq = seq
                if h.stamp_ns == 0:
                    h.stamp_ns = self._node.clock.now_ns()
                h.wall_ns = time.time_ns()
                if frame_id is not None:
                    h.frame_id = frame_id
            sender = self._node.sender
            if sender is not None:
                sender.put(self._pub, msg.SerializeToString())
            else:
                self._pub.put(msg.SerializeToString())
        if self._tracked and wake:
            self._node.note_sent(self.key)
        self._node.counters.inc("published")
        return seq

    @property
    def seq(self) -> int:
        return self._seq

    def has_subscribers(self) -> bool:
        """True if any subscriber on the bus matches this key (zenoh matching status).
        Lets a producer skip work nobody consumes (the sim does not render an unwatched camera)."""
        try:
            st: Any = self._pub.matching_status  # a MatchingStatus at run time (the stub says bool)
            return bool(getattr(st, "matching", st))
        except Exception:  # a closing session: assume someone listens
            return True

    def undeclare(self) -> None:
        self._pub.undeclare()


class Subscriber(Generic[M]):
    """Typed subscriber. With a callback, calls it (errors counted, never raised); without, keeps a
    bounded queue (oldest dropped and counted: latest wins) and the latest message."""

    def __init__(
        self,
        node: "Node",
        key_expr: str,
        cls: type[M],
        callback: Callable[[M], None] | None,
        queue_size: int,
        with_key: bool = False,
        max_bytes: int = 0,
        on_too_large: Callable[[zenoh.ZBytes], None] | None = None,
        coordinator_origin: bool = False,
    ) -> None:
        self.key = key_expr
        self.cls = cls
        self._node = node
        self._callback = callback
        self._queue: collections.deque[M] = collections.deque(maxlen=max(1, queue_size))
        #: the node's one condition: every wait of the process re-checks on every message
        self._cond = node.clock.cond
        #: the sim (the lockstep coordinator) publishes this key: its samples stamped at a released
        #: tick are delivered at that tick, everyone else's at the next one
        self.coordinator_origin = coordinator_origin
        self._latest: M | None = None
        self._latest_key: str = ""
        self._latest_wall = 0.0
        self.received = 0
        self.dropped = 0
        self.rejected = 0
        self._max_bytes = max_bytes
        self._on_too_large = on_too_large
        self._sub = node.session.declare_subscriber(key_expr, node.callback(self._on_sample))

    def _too_large(self, sample: zenoh.Sample) -> None:
        """A payload above ``max_bytes``: counted ``too_large`` and dropped before it is decoded."""
        node = self._node
        self.rejected += 1
        node.counters.inc("too_large")
        node.ratelog.warning(f"{self.key}:too_large", "dropped sample", key=str(sample.key_expr), reason="too_large",
                             size=len(sample.payload), max_bytes=self._max_bytes)
        if self._on_too_large is not None:
            try:
                self._on_too_large(sample.payload)
            except Exception as exc:
                node.counters.inc("handler_error")
                node.ratelog.warning(f"{self.key}:handler", "handler failed", key=self.key, error=repr(exc))

    def _on_sample(self, sample: zenoh.Sample) -> None:
        node = self._node
        if self._max_bytes and len(sample.payload) > self._max_bytes:
            self._too_large(sample)
            return
        try:
            msg = decode(sample.payload.to_bytes(), str(sample.encoding), self.cls)
        except DecodeFailure as exc:
            self.rejected += 1
            node.counters.inc(exc.code)
            node.ratelog.warning(f"{self.key}:{exc.code}", "dropped sample", key=str(sample.key_expr),
                                 reason=exc.code, error=str(exc))
            return
        except Exception as exc:  # never let a callback thread die
            node.counters.inc("decode_error")
            node.ratelog.warning(f"{self.key}:internal", "dropped sample", key=str(sample.key_expr), error=repr(exc))
            return
        if node.lockstep is not None:  # delivered by the release that covers its stamp
            node.lockstep.hold(self, msg, str(sample.key_expr), sample.payload.to_bytes())
            return
        self.deliver(msg, str(sample.key_expr))

    def deliver(self, msg: M, key: str) -> None:
        """Hand a decoded message to the callback or the queue (at once, or at a lockstep release)."""
        node = self._node
        self.received += 1
        node.counters.inc("received")
        if self._callback is not None:
            try:
                self._callback(msg)
            except Exception as exc:
                node.counters.inc("handler_error")
                node.ratelog.warning(f"{self.key}:handler", "handler failed", key=self.key, error=repr(exc))
            with self._cond:
                self._latest, self._latest_key, self._latest_wall = msg, key, self._age_clock()
                self._cond.notify_all()
            return
        with self._cond:
            if len(self._queue) == self._queue.maxlen:
                self.dropped += 1
                node.counters.inc("dropped")
            self._queue.append(msg)
            self._latest, self._latest_key, self._latest_wall = msg, key, self._age_clock()
            self._cond.notify_all()

    def _timeouts(self, timeout_s: float | None) -> dict[str, Any]:
        """A wait's timeout: bus seconds under lockstep (a match is a function of its seed), wall
        seconds otherwise."""
        if timeout_s is None:
            return {}
        return {"timeout_s": timeout_s} if self._node.clock.lockstep else {"wall_timeout_s": timeout_s}

    def recv(self, timeout_s: float | None = None, *, wake: bool = True) -> M:
        """Next queued message (oldest first); raises BusTimeout after ``timeout_s`` seconds (wall
        seconds; bus seconds under lockstep).

        ``wake=False``, under lockstep: a message on this key does not call for a barrier step of
        its own; the wait ends at the next step that delivers one (another participant's, or the
        timeout's). For a consumer that handles each message as a function of its content alone (the
        referee scores each truth by its stamp), so handling it a little later changes nothing."""
        with self._cond:
            on = (self.key,) if wake else ()
            if not self._node.clock.wait(lambda: bool(self._queue), on=on, **self._timeouts(timeout_s)):
                raise BusTimeout(f"no {self.cls.DESCRIPTOR.full_name} on {self.key} within {timeout_s} s")
            return self._queue.popleft()

    @property
    def pending(self) -> int:
        """How many messages are queued (a wait's predicate; :meth:`recv` takes them)."""
        return len(self._queue)

    def drain(self) -> list[M]:
        """Every queued message, oldest first, emptying the queue."""
        with self._cond:
            out = list(self._queue)
            self._queue.clear()
            return out

    def _age_clock(self) -> float:
        """What a message's age is measured on: the bus clock under lockstep, else wall time."""
        clock = self._node.clock
        return clock.now() if clock.lockstep else time.monotonic()

    def latest(self, max_age_s: float | None = None) -> M | None:
        """The most recent message, or None if none (or older than ``max_age_s`` seconds: wall
        seconds, bus seconds under lockstep)."""
        with self._cond:
            if self._latest is None:
                return None
            if max_age_s is not None and self._age_clock() - self._latest_wall > max_age_s:
                return None
            return self._latest

    @property
    def latest_key(self) -> str:
        return self._latest_key

    def wait_latest(self, timeout_s: float, predicate: Callable[[M], bool] | None = None) -> M:
        """Block until a message (satisfying ``predicate``) has arrived; returns it. ``timeout_s``:
        wall seconds (bus seconds under lockstep)."""
        def ok() -> bool:
            m = self._latest
            return m is not None and (predicate is None or predicate(m))

        with self._cond:
            if not self._node.clock.wait(ok, on=(self.key,), **self._timeouts(timeout_s)):
                raise BusTimeout(f"no matching {self.cls.DESCRIPTOR.full_name} on {self.key} within {timeout_s} s")
            m = self._latest
            if m is None:  # ok() said otherwise: never
                raise BusTimeout(f"no {self.cls.DESCRIPTOR.full_name} on {self.key}")
            return m

    @property
    def node(self) -> "Node":
        return self._node

    def undeclare(self) -> None:
        self._sub.undeclare()


class Undeclarable(Protocol):
    def undeclare(self) -> None: ...


def undeclare_all(endpoints: Iterable[Undeclarable]) -> None:
    """Undeclare each of ``endpoints`` (typed or raw Zenoh ones), going on past any that fails (a
    session closing under them)."""
    for e in endpoints:
        try:
            e.undeclare()
        except Exception:
            pass


class Queryable(Generic[Req, Resp]):
    """Answers typed requests; a bad request gets an error reply (and a counter), never a crash."""

    def __init__(self, node: "Node", key_expr: str, req_cls: type[Req], resp_cls: type[Resp],
                 handler: Callable[[Req], Resp], workers: int = 0) -> None:
        self.key = key_expr
        self._node = node
        # handlers that block (waiting on the robot) run on worker threads, never on Zenoh's
        self._pool = concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="q") if workers > 0 else None
        self._req_cls = req_cls
        self._resp_cls = resp_cls
        self._handler = handler
        self._enc = encoding_for(resp_cls)
        self._q = node.session.declare_queryable(key_expr, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        agent = self._node.lockstep
        if agent is not None:  # answered once this participant is settled: a function of the tick
            att = query.attachment
            qid = att.to_string() if att is not None else ""
            agent.defer_query(lambda: self._node.spawn(f"q:{self.key}", self._answer, query, on_exit=lambda: agent.query_done(qid)), qid)
            return
        if self._pool is not None:
            self._pool.submit(self._answer, query)
        else:
            self._answer(query)

    def _answer(self, query: zenoh.Query) -> None:
        node = self._node
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            enc = str(query.encoding) if query.encoding is not None else ""
            req = decode(payload, enc, self._req_cls)
        except DecodeFailure as exc:
            node.counters.inc(exc.code)
            node.ratelog.warning(f"{self.key}:{exc.code}", "bad request", key=self.key, error=str(exc))
            query.reply_err(f"{exc.code}: {exc}")
            query.drop()
            return
        node.counters.inc("requests")
        try:
            resp = self._handler(req)
        except Exception as exc:
            node.counters.inc("handler_error")
            node.ratelog.warning(f"{self.key}:handler", "handler failed", key=self.key, error=repr(exc))
            query.reply_err(f"internal: {exc!r}")
            query.drop()
            return
        agent = node.lockstep
        if agent is not None:  # the tick it was answered at: the asker takes it no earlier than there
            query.reply(query.key_expr, resp.SerializeToString(), encoding=self._enc, attachment=f"@{agent.tick_ns}")
        else:
            query.reply(query.key_expr, resp.SerializeToString(), encoding=self._enc)
        query.drop()  # the final reply goes now, not when the object is collected

    def undeclare(self) -> None:
        self._q.undeclare()
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
