"""Lease: this node's hold on an arm's exclusive lease (see ``bridge/lease.py`` for the bridge side).

One :class:`Lease` per node and arm (:func:`lease_for`), shared by that node's :class:`~pickbus.client.Arm`
and :class:`~pickbus.client.Gripper`. Its holder name is the node's service name; the node's liveliness
token renews it (a node without a token cannot hold a lease). :meth:`Lease.ensure` acquires it on
first use and returns the lease id every command carries; :meth:`Lease.acquire` with
``takeover=True`` takes it from another holder deliberately. A takeover by someone else is seen on
``lease_state``: the id is dropped and the next command asks again (and is refused while the other
holds it: :class:`LeaseError` with code ``NOT_LEASE_HOLDER`` and the holder named in the text).

A bridge that restarted has forgotten every lease: its ``lease_state`` says the arm is free while
this node still has the old id, and a command carrying it is refused ``NOT_LEASE_HOLDER`` ("not
from this bridge run"). A free ``lease_state`` while holding an id is checked with a QUERY (a free
state put just before our grant may arrive after it); when the bridge confirms that this node does
not hold the lease, the id is dropped (``lost_reason`` says why) and the next command acquires it
again.

Heartbeat (``heartbeat_ms``, default ``PICKBUS_LEASE_HEARTBEAT_MS``, 0: none): the lease is asked
for with that period and, while this node holds it, a thread puts a LeaseHeartbeat every period
(wall time: it tells the bridge's host that the network still carries this node); the bridge
releases a lease whose heartbeats stopped for 3 periods and brakes the arm (``bridge/lease.py``).
The two-host deployment's strategy sets it. Never under lockstep time (``PICKBUS_CLOCK=lockstep``:
one machine, whose clock pauses at every barrier, so a wall-timed message would change the match).
"""

from __future__ import annotations

import logging
import threading
import time
import weakref

from pickbus.bus import keys
from pickbus.bus.lockstep import clock_mode
from pickbus.bus.node import Node
from pickbus import environment
from pickbus.errors import CodedError, PickbusError
from pickbus.log import kv
from pickbus.v1 import robot_pb2 as R

__all__ = ["Lease", "LeaseError", "lease_for"]

_log = logging.getLogger("pickbus.client")
L = R.LeaseRequest


class LeaseError(CodedError):
    """The bridge refused a lease request (``code``: the RefusalCode name, ``NOT_LEASE_HOLDER`` while
    another service holds the arm; the text names it)."""


class Lease:
    """The exclusive lease of ``arm`` for ``node`` (holder: ``node.service``)."""

    def __init__(self, node: Node, arm: str, *, timeout_s: float = 5.0, heartbeat_ms: int | None = None) -> None:
        self.node = node
        self.arm = arm
        self.timeout_s = timeout_s
        self.heartbeat_ms = (environment.milliseconds("PICKBUS_LEASE_HEARTBEAT_MS") if heartbeat_ms is None
                             else max(0, int(heartbeat_ms)))
        if self.heartbeat_ms and clock_mode() == "lockstep":
            self.heartbeat_ms = 0   # lockstep: one machine, its time paused at barriers (module docstring)
        self._beats: threading.Thread | None = None
        self._beat_stop = threading.Event()
        self._lock = threading.Lock()      # one request at a time (acquire, release)
        self._id_lock = threading.Lock()   # the id and lost_reason; never held while asking the bridge
        self._id = ""
        self._checking = False      # a check of a free lease_state is under way
        self.holder = ""            # the holder named by the bridge's last word
        self.lost_reason = ""       # why this node lost it (takeover by X, ...), "" if never
        self._state = node.subscribe(keys.LEASE_STATE, R.LeaseState, self._on_state, queue_size=1, arm=arm)

    @property
    def id(self) -> str:
        """The lease id while this node holds the lease, else ``""``."""
        return self._id

    def _on_state(self, s: R.LeaseState) -> None:
        self.holder = s.holder
        check = ""
        with self._id_lock:
            # a new holder takes it from us (a takeover); a "free" state may be one put before our
            # grant that arrived after the reply, or a restarted bridge's: ask the bridge (our own
            # release clears the id itself)
            if self._id and s.holder and s.holder != self.node.service:
                self._id = ""
                self.lost_reason = s.reason or f"now held by {s.holder}"
                _log.warning("arm lease lost", extra=kv(arm=self.arm, holder=s.holder, reason=s.reason))
            elif self._id and not s.holder and not self._checking:
                self._checking = True
                check = self._id
        if check:   # not on the bus's callback thread: the check waits for a reply
            threading.Thread(target=self._check_free, args=(check, s.reason), name=f"lease-check-{self.arm}",
                             daemon=True).start()

    def _check_free(self, lease_id: str, reason: str) -> None:
        """The bridge said the arm is free while this node holds ``lease_id``: drop the id if the
        bridge confirms (it restarted, or freed the lease); keep it if it names this node."""
        try:
            r = self._ask(L.QUERY, timeout_s=min(self.timeout_s, 2.0))
        except PickbusError:
            return   # no answer (a bridge still starting): the next free state asks again
        finally:
            with self._id_lock:
                self._checking = False
        if r.holder == self.node.service:
            return
        with self._id_lock:
            if self._id != lease_id:
                return   # acquired again meanwhile
            self._id = ""
            self.lost_reason = (f"the bridge no longer has this lease (lease_state: {reason or 'free'}; "
                                f"{r.message}): it restarted or freed it; the next command acquires it again")
        _log.warning("arm lease lost", extra=kv(arm=self.arm, holder=r.holder, reason=self.lost_reason))

    def _ask(self, action: "R.LeaseRequest.Action.ValueType", timeout_s: float | None = None) -> R.LeaseReply:
        beat = self.heartbeat_ms if action in (L.ACQUIRE, L.TAKEOVER) else 0
        r = self.node.query(keys.LEASE, R.LeaseRequest(action=action, holder=self.node.service, heartbeat_ms=beat),
                            R.LeaseReply, arm=self.arm, timeout_s=self.timeout_s if timeout_s is None else timeout_s)
        self.holder = r.holder
        return r

    def acquire(self, *, takeover: bool = False) -> str:
        """Acquire (or, ``takeover=True``, take over) the lease; returns its id. LeaseError if refused."""
        with self._lock:
            # a node's liveliness token reaches the bridge a moment after the node joins: until the
            # bridge has seen it, the answer is NOT_READY; ask again for up to timeout_s (wall)
            deadline = time.monotonic() + self.timeout_s
            while True:
                r = self._ask(L.TAKEOVER if takeover else L.ACQUIRE)
                if r.granted or r.code != R.NOT_READY or time.monotonic() > deadline:
                    break
                self.node.clock.sleep(0.05, wall_timeout_s=0.05)
            if not r.granted:
                raise LeaseError(R.RefusalCode.Name(r.code), r.message)
            with self._id_lock:
                self._id = r.lease_id
                self.lost_reason = ""
            if self.heartbeat_ms and self._beats is None:
                self._beats = threading.Thread(target=self._beat_loop, name=f"lease-heartbeat-{self.arm}", daemon=True)
                self._beats.start()
        _log.info("arm lease held", extra=kv(arm=self.arm, holder=self.node.service, takeover=takeover,
                                             heartbeat_ms=self.heartbeat_ms))
        return r.lease_id

    def _beat_loop(self) -> None:
        """A LeaseHeartbeat every ``heartbeat_ms`` (wall) while this node holds the lease."""
        pub = self.node.publisher(keys.LEASE_HEARTBEAT, R.LeaseHeartbeat, arm=self.arm)
        period = self.heartbeat_ms / 1e3
        while not self._beat_stop.wait(period):
            lease_id = self._id
            if not lease_id:
                continue
            try:
                pub.put(R.LeaseHeartbeat(lease_id=lease_id))
            except Exception:   # the node closed
                return

    def close(self) -> None:
        """Stop the heartbeat (the lease itself is released by :meth:`release` or the node's exit)."""
        self._beat_stop.set()

    def refused(self, lease_id: str, reason: str) -> None:
        """A command sent under ``lease_id`` was refused NOT_LEASE_HOLDER: the id is dead (a
        restarted bridge, a takeover); the next command acquires the lease again, at once rather
        than at the next ``lease_state``."""
        with self._id_lock:
            if not lease_id or self._id != lease_id:
                return
            self._id = ""
            self.lost_reason = f"a command under it was refused: {reason}"
        _log.warning("arm lease lost", extra=kv(arm=self.arm, reason=self.lost_reason))

    def ensure(self) -> str:
        """The lease id, acquiring the lease first if this node does not hold it."""
        return self._id or self.acquire()

    def release(self) -> None:
        """Give the lease back (nothing if this node does not hold it)."""
        with self._lock:
            with self._id_lock:
                if not self._id:
                    return
                self._id = ""
            r = self._ask(L.RELEASE)
        if not r.granted:
            _log.warning("lease release refused", extra=kv(arm=self.arm, reason=r.message))

    def query(self) -> R.LeaseReply:
        """Who holds the lease (``holder``, ``""`` = free) and the bridge's text."""
        return self._ask(L.QUERY)


_LEASES: "weakref.WeakKeyDictionary[Node, dict[str, Lease]]" = weakref.WeakKeyDictionary()
_LOCK = threading.Lock()


def lease_for(node: Node, arm: str) -> Lease:
    """The one Lease of ``node`` on ``arm`` (made on first use)."""
    with _LOCK:
        per = _LEASES.setdefault(node, {})
        if arm not in per:
            per[arm] = Lease(node, arm)
        return per[arm]
