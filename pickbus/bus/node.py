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

import logging
import os
import socket
import threading
import time
from typing import Any, Callable, Iterable, TypeVar

import zenoh
from google.protobuf.message import Message

from pickbus import __version__
from pickbus.bus import keys
from pickbus.bus.clock import BusClock
from pickbus.bus.compute_cost import ComputeCost
from pickbus.bus.endpoints import Publisher, Queryable, Subscriber, check_row
from pickbus.bus.sender import OrderedSender
from pickbus.bus.codec import DecodeFailure, decode, encoding_for
from pickbus.bus.config import BusConfig
from pickbus.bus.counters import Counters
from pickbus.bus.keys import KeySpec
from pickbus.bus.lockstep import LockstepAgent, clock_mode, participants_from_env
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
        self._sent_lock = threading.Lock()
        if clock and clock_mode() == "lockstep" and service in participants_from_env():
            self.lockstep = LockstepAgent(self, self.clock.cond)
            self.clock.agent = self.lockstep
        elif clock:
            self._clock_sub = self.subscribe(keys.CLOCK, common_pb2.Clock, lambda c: self.clock.update(c.sim_time_ns))
        self._status_stop = threading.Event()
        self._status_kick = threading.Event()
        self._status_thread: threading.Thread | None = None
        #: the status publisher and its message, once started; the lock keeps each status's build and
        #: put together, so a later phase is never overtaken on the bus by an earlier one
        self._status_out: tuple[Publisher[common_pb2.ServiceStatus], Callable[[], common_pb2.ServiceStatus]] | None = None
        self._status_lock = threading.Lock()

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
        check_row(spec, key_expr, ("pub", "sub"), (spec.msg_type, cls))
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
        check_row(spec, key_expr, ("pub", "sub"), (spec.msg_type, cls))
        return Subscriber(self, key_expr, cls, callback, queue_size, max_bytes=max_bytes, on_too_large=on_too_large,
                          coordinator_origin=keys.from_bridge(spec))

    def note_sent(self, key: str) -> None:
        """A publisher of this node put on ``key``: told to the lockstep barrier (a participant's
        marker lists it; the coordinator reads :attr:`sent_keys`)."""
        if self.lockstep is not None:
            self.lockstep.sent(key)
        elif self.sent_keys is not None:
            with self._sent_lock:   # any thread of the node may put; the coordinator takes the set
                self.sent_keys.add(key)

    def take_sent_keys(self) -> set[str]:
        """The keys put since the previous call (the coordinator's, once per step), atomically."""
        with self._sent_lock:
            taken = self.sent_keys or set()
            if self.sent_keys is not None:
                self.sent_keys = set()
        return taken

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
        check_row(spec, key_expr, ("query",), (spec.msg_type, req_cls), (spec.reply_type, resp_cls))
        return Queryable(self, key_expr, req_cls, resp_cls, handler, workers)

    def query(self, spec: KeySpec, request: Message, resp_cls: type[Resp], *, arm: str | None = None,
              timeout_s: float = 2.0) -> Resp:
        """Send ``request`` to the queryable of row ``spec``; the first typed reply, or raise
        (KeyTypeError before sending if the row's types differ; BusTimeout without a reply; BusError
        for an error reply, or if this node's session is closed, even under a waiting thread)."""
        key_expr = spec.expr(self.cell, arm)
        check_row(spec, key_expr, ("query",), (spec.msg_type, type(request)), (spec.reply_type, resp_cls))
        if self.lockstep is not None:
            replies = self._lockstep_get(key_expr, request, timeout_s)
        else:
            try:
                replies = list(self.session.get(key_expr, payload=request.SerializeToString(),
                                                encoding=encoding_for(type(request)), timeout=timeout_s))
            except zenoh.ZError as exc:   # the session closed under a waiting thread (a node shutting down)
                raise BusError(f"{key_expr}: {exc}") from None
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

    def watch_alive(self, service_glob: str, callback: Callable[[str, bool], None]) -> zenoh.Subscriber[None]:
        """Call ``callback(service, alive)`` when a matching token appears or vanishes (with history)
        until the returned subscriber is undeclared (or the node closes)."""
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
        """Publish ServiceStatus on ``pickbus/<cell>/<service>/status`` at the key table's rate (wall time;
        10 Hz in the node's first 3 s, :func:`pickbus.bus.keys.status_period_s`)."""
        pub = self.publisher(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service=self.service)
        fn = status_fn or self.status_message

        self._status_out = (pub, fn)

        def loop() -> None:
            while True:
                self._status_kick.wait(keys.status_period_s(time.monotonic() - self._started_wall))
                self._status_kick.clear()
                if self._status_stop.is_set():
                    return
                self._put_status()

        self._status_thread = threading.Thread(target=loop, name=f"{self.service}-status", daemon=True)
        self._status_thread.start()

    def _put_status(self) -> None:
        out = self._status_out
        if out is None or self._status_stop.is_set():
            return
        with self._status_lock:
            try:
                out[0].put(out[1]())
            except Exception as exc:
                self.ratelog.warning("status", "status publish failed", error=repr(exc))

    def publish_status_now(self) -> None:
        """Publish the status at once (a state change), not only at the next period: from the status
        thread, woken (what a Zenoh callback calls: it must not block; changes close together go out
        as one status, the latest)."""
        self._status_kick.set()

    def publish_status_here(self) -> None:
        """Publish the status now, from the calling thread, before returning: a phase change that every
        status consumer sees however short it is (the strategy's transitions). Not from a Zenoh callback."""
        self._put_status()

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
