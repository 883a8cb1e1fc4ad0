"""A service's presence on the bus: one Zenoh session, typed endpoints, a liveliness token,
counters, a status publisher and the bus clock.

Zenoh callbacks only decode and enqueue (or call a short handler); a bad sample is dropped with a
rate-limited log line and a counter (``decode_error``, ``wrong_type``, ``bad_encoding``), never an
exception that kills the service.

Endpoints are declared from a row of the key table (:mod:`pickbus.bus.keys`) plus the arm or
service its template needs; a message class the row does not carry raises
:class:`~pickbus.errors.KeyTypeError` at declaration, naming both types and the key.

>>> with Node("my-service") as node:                        # doctest: +SKIP
...     pub = node.publisher(keys.JOINT_TARGET, JointTarget, arm="blue")
...     sub = node.subscribe(keys.JOINT_STATE, JointState, arm="blue")
...     msg = sub.recv(timeout_s=1.0)
"""

from __future__ import annotations

import collections
import concurrent.futures
import logging
import os
import socket
import threading
import time
from typing import Any, Callable, Generic, Iterable, TypeVar

import zenoh
from google.protobuf.message import Message

from pickbus import __version__
from pickbus.bus import keys
from pickbus.bus.clock import BusClock
from pickbus.bus.compute_cost import ComputeCost
from pickbus.bus.sender import OrderedSender
from pickbus.bus.codec import DecodeFailure, decode, encoding_for
from pickbus.bus.config import BusConfig
from pickbus.bus.counters import Counters
from pickbus.bus.keys import KeySpec
from pickbus.bus.lockstep import LockstepAgent, clock_mode, participants_from_env
from pickbus.bus.wire import type_name
from pickbus.errors import BusError, BusTimeout, KeyTypeError
from pickbus.log import RateLimitedLog
from pickbus.security.identities import identity_for
from pickbus.v1 import common_pb2

__all__ = ["Node", "Publisher", "Subscriber", "Queryable"]

M = TypeVar("M", bound=Message)
Req = TypeVar("Req", bound=Message)
Resp = TypeVar("Resp", bound=Message)

_log = logging.getLogger("pickbus.bus")
_HOST = socket.gethostname()
_U64_MAX = 2**64 - 1  #: the largest value a Counter (uint64) holds


def _check(spec: KeySpec, key_expr: str, kinds: tuple[str, ...], *types: tuple[str, type[Message]]) -> None:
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


def zenoh_qos(qos: str) -> tuple[zenoh.Priority, bool]:
    """(priority, express) of a traffic class; ValueError lists the classes."""
    if os.environ.get("PICKBUS_QOS", "on").lower() in ("off", "0", "false", "no") or clock_mode() == "lockstep":
        # lockstep: one priority, batched in order, so a participant's messages reach each receiver
        # before its Done marker (the barrier's FIFO argument, pickbus.bus.lockstep)
        return zenoh.Priority.DATA, False
    try:
        return _ZENOH_QOS[qos]
    except KeyError:
        raise ValueError(f"unknown qos {qos!r}; valid: {', '.join(_ZENOH_QOS)}") from None


class Publisher(Generic[M]):
    """Publishes messages of one type on one key, stamping their ``header`` if they have one."""

    def __init__(self, node: "Node", key_expr: str, cls: type[M], *, drop_when_congested: bool,
                 qos: str = "data") -> None:
        self.key = key_expr
        self.cls = cls
        self._node = node
        self._seq = 0
        self._lock = threading.Lock()
        cc = zenoh.CongestionControl.DROP if drop_when_congested else zenoh.CongestionControl.BLOCK
        priority, express = zenoh_qos(qos)
        self._pub = node.session.declare_publisher(key_expr, encoding=encoding_for(cls), congestion_control=cc,
                                                   priority=priority, express=express)
        self._has_header = "header" in cls.DESCRIPTOR.fields_by_name
        self._tracked = not key_expr.startswith(f"{keys.ROOT}/{node.cell}/lockstep/")

    def put(self, msg: M, *, frame_id: str | None = None) -> int:
        """Publish ``msg``; returns its sequence number. A header's ``stamp_ns`` left 0 gets bus time."""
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
        if self._tracked:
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

    def recv(self, timeout_s: float | None = None) -> M:
        """Next queued message (oldest first); raises BusTimeout after ``timeout_s`` seconds (wall
        seconds; bus seconds under lockstep)."""
        with self._cond:
            if not self._node.clock.wait(lambda: bool(self._queue), on=(self.key,), **self._timeouts(timeout_s)):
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


class Node:
    """One service's bus session. Use as a context manager; :meth:`close` undeclares everything.

    service: instance name, used for the liveliness token ``pickbus/<cell>/alive/<service>``.
    clock: subscribe to the bus clock (sim time) so :attr:`clock` follows the sim.
    """

    def __init__(self, service: str, config: BusConfig | None = None, *, clock: bool = True,
                 liveliness: bool = True) -> None:
        self.service = service
        # the credentials of this node's identity (PICKBUS_SECRETS), from one place for every node
        self.config = (config or BusConfig.from_env()).for_identity(identity_for(service))
        self._in_order = clock_mode() == "lockstep"
        self.cell = self.config.cell
        self.counters = Counters()
        self.ratelog = RateLimitedLog(logging.getLogger(f"pickbus.{service}"))
        self.clock = BusClock()
        #: sim time charged per decision under lockstep (PICKBUS_COMPUTE_COST; pickbus.bus.compute_cost)
        self.compute_cost = ComputeCost.from_env()
        #: the ordered sender when :meth:`defer_puts` was called (None: puts go out from the caller)
        self.sender: OrderedSender | None = None
        self._closed = False
        self._started_wall = time.monotonic()
        try:
            self.session = zenoh.open(zenoh.Config.from_json5(self.config.zenoh_json()))
        except Exception as exc:
            raise BusError(f"cannot open the bus ({self.config.mode} to {','.join(self.config.connect)}): {exc}") from exc
        self._token = (
            self.session.liveliness().declare_token(keys.ALIVE.expr(self.cell, service=service)) if liveliness
            else None
        )
        self._clock_sub: Subscriber[common_pb2.Clock] | None = None
        #: the lockstep barrier agent when this service is a participant (PICKBUS_CLOCK=lockstep and
        #: listed in PICKBUS_LOCKSTEP_PARTICIPANTS): the releases set its clock, not the clock key
        self.lockstep: LockstepAgent | None = None
        #: keys put since the lockstep coordinator last cleared it (None: not tracked)
        self.sent_keys: set[str] | None = None
        if clock and clock_mode() == "lockstep" and service in participants_from_env():
            self.lockstep = LockstepAgent(self, self.clock.cond)
            self.clock.agent = self.lockstep
        elif clock:
            self._clock_sub = self.subscribe(keys.CLOCK, common_pb2.Clock, lambda c: self.clock.update(c.sim_time_ns))
        self._status_stop = threading.Event()
        self._status_kick = threading.Event()
        self._status_thread: threading.Thread | None = None

    def defer_puts(self) -> OrderedSender:
        """From now on every publisher of this node puts through one ordered sender thread
        (:mod:`pickbus.bus.sender`: the same order, off the caller's thread). For a loop whose puts
        would otherwise hold it (the sim). Idempotent."""
        if self.sender is None:
            self.sender = OrderedSender(f"{self.service}-sender")
        return self.sender

    # -- typed endpoints, declared from key-table rows ----------------------------------------
    def publisher(self, spec: KeySpec, cls: type[M], *, arm: str | None = None, service: str | None = None,
                  drop_when_congested: bool = False, topic: str | None = None) -> Publisher[M]:
        """Publish ``cls`` on row ``spec`` (with its ``arm`` / ``service`` / ``topic``); KeyTypeError if
        the row carries another type."""
        key_expr = spec.expr(self.cell, arm, service, topic)
        if "*" in key_expr:
            raise KeyError(f"a publisher needs one concrete key, not {key_expr!r}")
        _check(spec, key_expr, ("pub", "sub"), (spec.msg_type, cls))
        return Publisher(self, key_expr, cls, drop_when_congested=drop_when_congested, qos=spec.qos)

    def subscribe(self, spec: KeySpec, cls: type[M], callback: Callable[[M], None] | None = None, *,
                  arm: str | None = None, service: str | None = None, queue_size: int = 64, max_bytes: int = 0,
                  on_too_large: Callable[[zenoh.ZBytes], None] | None = None,
                  topic: str | None = None) -> Subscriber[M]:
        """Subscribe to row ``spec`` (``arm="*"``: every arm; ``topic="**"``: every topic of a
        ``{topic}`` row); KeyTypeError if it carries another type.

        max_bytes > 0: a larger payload is dropped before it is decoded (counted ``too_large``) and
        handed to ``on_too_large`` (e.g. to answer it), so its size never turns into parsed memory.
        """
        key_expr = spec.expr(self.cell, arm, service, topic)
        _check(spec, key_expr, ("pub", "sub"), (spec.msg_type, cls))
        return Subscriber(self, key_expr, cls, callback, queue_size, max_bytes=max_bytes, on_too_large=on_too_large,
                          coordinator_origin=keys.from_bridge(spec))

    def note_sent(self, key: str) -> None:
        """A publisher of this node put on ``key``: told to the lockstep barrier (a participant's
        marker lists it; the coordinator reads :attr:`sent_keys`)."""
        if self.lockstep is not None:
            self.lockstep.sent(key)
        elif self.sent_keys is not None:
            self.sent_keys.add(key)

    def callback(self, fn: Callable[[zenoh.Sample], None]) -> Any:
        """A subscriber's handler. Under lockstep time it runs on Zenoh's receiving thread itself
        (``indirect=False``), so the samples of one sender reach every subscriber of this session in
        the order they were sent (the barrier's FIFO argument); otherwise on a thread of its own."""
        if self._in_order:
            return zenoh.handlers.Callback(fn, indirect=False)
        return fn

    def raw_subscribe(self, key_expr: str, callback: Callable[[bytes], None]) -> object:
        """A plain subscription (payload bytes to ``callback`` on Zenoh's thread, errors counted):
        for the lockstep protocol's own keys, which no barrier may hold."""
        def on(sample: zenoh.Sample) -> None:
            try:
                callback(sample.payload.to_bytes())
            except Exception as exc:
                self.counters.inc("handler_error")
                self.ratelog.warning(f"{key_expr}:handler", "handler failed", key=key_expr, error=repr(exc))

        return self.session.declare_subscriber(key_expr, self.callback(on))

    def spawn(self, name: str, target: Callable[..., object], *args: object,
              on_exit: Callable[[], None] | None = None) -> threading.Thread:
        """Start a daemon thread running ``target(*args)``; under lockstep it is a registered
        thread of the barrier (counted from before it starts until it ends)."""
        agent = self.lockstep
        ready = threading.Event()

        def main() -> None:
            if agent is not None:
                agent.register(name)
            ready.set()
            try:
                target(*args)
            except Exception as exc:
                self.counters.inc("thread_error")
                self.ratelog.warning(f"thread:{name}", "thread failed", thread=name, error=repr(exc))
            finally:
                if on_exit is not None:
                    on_exit()
                if agent is not None:
                    agent.unregister()

        t = threading.Thread(target=main, name=name, daemon=True)
        if agent is not None:
            with agent.cond:  # registered before anyone can see the process settled without it
                t.start()
                while not ready.is_set():
                    agent.cond.wait(0.01)
        else:
            t.start()
        return t

    def queryable(self, spec: KeySpec, req_cls: type[Req], resp_cls: type[Resp],
                  handler: Callable[[Req], Resp], *, arm: str | None = None,
                  workers: int = 0) -> Queryable[Req, Resp]:
        """Answer typed requests on row ``spec``; ``workers > 0`` runs a blocking handler on that many
        threads. KeyTypeError if the row's request or reply type differs."""
        key_expr = spec.expr(self.cell, arm)
        _check(spec, key_expr, ("query",), (spec.msg_type, req_cls), (spec.reply_type, resp_cls))
        return Queryable(self, key_expr, req_cls, resp_cls, handler, workers)

    def query(self, spec: KeySpec, request: Message, resp_cls: type[Resp], *, arm: str | None = None,
              timeout_s: float = 2.0) -> Resp:
        """Send ``request`` to the queryable of row ``spec``; the first typed reply, or raise
        (KeyTypeError before sending if the row's types differ)."""
        key_expr = spec.expr(self.cell, arm)
        _check(spec, key_expr, ("query",), (spec.msg_type, type(request)), (spec.reply_type, resp_cls))
        if self.lockstep is not None:
            replies = self._lockstep_get(key_expr, request, timeout_s)
        else:
            replies = list(self.session.get(key_expr, payload=request.SerializeToString(),
                                            encoding=encoding_for(type(request)), timeout=timeout_s))
        errors: list[str] = []
        for reply in replies:
            if reply.ok is not None:
                s = reply.ok
                try:
                    return decode(s.payload.to_bytes(), str(s.encoding), resp_cls)
                except DecodeFailure as exc:
                    errors.append(str(exc))
            else:
                errors.append(reply.err.payload.to_string() if reply.err is not None else "error")
        if errors:
            raise BusError(f"{key_expr}: {'; '.join(errors)}")
        raise BusTimeout(f"no reply from {key_expr} within {timeout_s} s (is the service running?)")

    def _lockstep_get(self, key_expr: str, request: Message, timeout_s: float) -> list[zenoh.Reply]:
        """A participant's query: the thread waits (holding no barrier) for the first reply, with
        ``timeout_s`` on the bus clock; its id tells the coordinator who awaits what."""
        agent = self.lockstep
        if agent is None:
            raise BusError("a lockstep query needs a lockstep participant's node")
        qid = agent.query_id()
        got: list[tuple[int, zenoh.Reply]] = []
        finished = threading.Event()

        def on_reply(r: zenoh.Reply) -> None:
            tick = -1
            att = r.ok.attachment if r.ok is not None else None
            if att is not None:  # a participant answered at that tick: not to be taken before it
                try:
                    tick = int(att.to_string().lstrip("@"))
                except ValueError:
                    tick = -1
            with self.clock.cond:
                got.append((tick, r))
            agent.wake()

        def on_drop() -> None:
            finished.set()
            agent.wake()

        self.session.get(key_expr, zenoh.handlers.Callback(on_reply, on_drop), payload=request.SerializeToString(),
                         encoding=encoding_for(type(request)), attachment=qid, timeout=max(timeout_s, 3600.0),
                         consolidation=zenoh.ConsolidationMode.NONE)
        def ready() -> bool:
            return any(tick <= agent.tick_ns for tick, _ in got) or (finished.is_set() and not got)

        with self.clock.cond:
            self.clock.wait(ready, timeout_s=timeout_s, awaiting=qid)
            return [r for tick, r in got if tick <= agent.tick_ns]

    # -- liveliness --------------------------------------------------------------------------
    def live_services(self, timeout_s: float = 1.0) -> list[str]:
        """Names of the services whose liveliness token is present in this cell."""
        everyone = keys.ALIVE.expr(self.cell, service="*")
        prefix = everyone[:-1]
        names = []
        for reply in self.session.liveliness().get(everyone, timeout=timeout_s):
            if reply.ok is not None:
                names.append(str(reply.ok.key_expr)[len(prefix):])
        return sorted(set(names))

    def watch_alive(self, service_glob: str, callback: Callable[[str, bool], None]) -> object:
        """Call ``callback(service, alive)`` when a matching token appears or vanishes (with history)."""
        prefix = keys.ALIVE.expr(self.cell, service="*")[:-1]

        def on(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr)[len(prefix):]
            try:
                callback(name, sample.kind == zenoh.SampleKind.PUT)
            except Exception as exc:
                self.counters.inc("handler_error")
                self.ratelog.warning("alive", "liveliness handler failed", error=repr(exc))

        return self.session.liveliness().declare_subscriber(prefix + service_glob, on, history=True)

    # -- status ------------------------------------------------------------------------------
    def status_message(self, state: common_pb2.ServiceStatus.State.ValueType = common_pb2.ServiceStatus.RUNNING, phase: str = "",
                       last_error: str = "", extra: Iterable[tuple[str, int]] = ()) -> common_pb2.ServiceStatus:
        msg = common_pb2.ServiceStatus(service=self.service, state=state, phase=phase, last_error=last_error,
                                       version=__version__, uptime_s=time.monotonic() - self._started_wall,
                                       host=_HOST, pid=os.getpid())
        counts = self.counters.snapshot()
        counts.update(dict(extra))
        # a counter fed by hostile input (a sequence gap of 2^64) must not break the status: saturate
        msg.counters.extend(common_pb2.Counter(name=k, value=min(max(int(v), 0), _U64_MAX))
                            for k, v in sorted(counts.items()))
        return msg

    def start_status(self, status_fn: Callable[[], common_pb2.ServiceStatus] | None = None) -> None:
        """Publish ServiceStatus on ``pickbus/<cell>/<service>/status`` at the key table's rate (wall time)."""
        pub = self.publisher(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service=self.service)
        period_s = keys.SERVICE_STATUS.period_s
        fn = status_fn or self.status_message

        def loop() -> None:
            while True:
                self._status_kick.wait(period_s)
                self._status_kick.clear()
                if self._status_stop.is_set():
                    return
                try:
                    pub.put(fn())
                except Exception as exc:
                    self.ratelog.warning("status", "status publish failed", error=repr(exc))

        self._status_thread = threading.Thread(target=loop, name=f"{self.service}-status", daemon=True)
        self._status_thread.start()

    def publish_status_now(self) -> None:
        """Publish the status at once (a state change), not only at the next period."""
        self._status_kick.set()

    # -- lifecycle ---------------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        if self.sender is not None:
            self.sender.close()  # what the service put goes out before its publishers are undeclared
        self._status_stop.set()
        self._status_kick.set()
        if self.lockstep is not None:
            self.lockstep.close()
        self.clock.close()
        if self._status_thread is not None and self._status_thread is not threading.current_thread():
            self._status_thread.join(timeout=5.0)
        try:
            if self._token is not None:
                self._token.undeclare()
            self.session.close()
        except Exception as exc:  # closing must never raise at shutdown
            _log.debug("close: %r", exc)

    def __enter__(self) -> "Node":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
