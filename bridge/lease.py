"""The arm's exclusive lease, on the bridge side (the same for the sim and the real gateway).

One :class:`ArmLease` per arm answers ``pickbus/<cell>/robot/<arm>/lease`` (LeaseRequest ->
LeaseReply) and publishes ``.../lease_state`` (LeaseState) on every change and at 1 Hz:

- ACQUIRE: granted when the arm is free (or already held by the asker, who gets its lease id back),
  and only to a holder whose liveliness token ``pickbus/<cell>/alive/<holder>`` is present (under
  the ``secure`` profile the ACL lets an identity declare only its own token, so the holder's name
  is authenticated). The reply carries a random ``lease_id`` that only the holder receives; it
  starts with this bridge run's random epoch (``<epoch>.<random>``), so a lease from before a bridge
  restart is told apart from a released one.
- renewal: the holder's liveliness token. When it vanishes (a crash, a lost connection) the lease is
  released and the arm brakes and holds.
- heartbeat (optional, per lease): an ACQUIRE or TAKEOVER with ``heartbeat_ms`` > 0 promises a
  LeaseHeartbeat (``.../lease_heartbeat``, the lease id) at least that often. From its first
  heartbeat (a holder's thread starts a moment after the grant), after :data:`HEARTBEAT_MISSES`
  periods without one (wall time on this host: a network's silence) the
  lease is released (``holder X: no heartbeat for N ms``, counted ``lease_heartbeat_lost``) and the
  arm brakes: a link that stalls with its connection open (Wi-Fi out of range) keeps the holder's
  token until the transport lease runs out, the heartbeat notices within a few of its periods.
  :attr:`ArmLease.silent` names that holder until it acquires the lease again.
- RELEASE: only by the holder. TAKEOVER: deliberate; the arm brakes (the old holder's motion is not
  the new holder's), the old holder sees ``takeover by X`` on ``lease_state``, ``takeovers`` counts.
- QUERY: who holds it, changes nothing.
- :meth:`ArmLease.check`: a command from anyone but the holder (its ``lease`` field is not the
  lease id) is refused ``NOT_LEASE_HOLDER`` with text naming the holder. A ``stop`` is accepted from
  anyone, lease or not: safety first, anyone who may reach the arm may brake it. A free arm takes
  commands without a lease (as before the lease existed), unless ``required``. A command carrying a
  lease this bridge run never granted (the bridge restarted since: its holder still has the old id)
  is refused ``NOT_LEASE_HOLDER`` saying so (counted ``lease_stale``): never accepted, never silently
  dropped; the client sees the free lease on ``lease_state`` and acquires it again
  (:class:`pickbus.client.lease.Lease`).
- reserved (``--lease 'strategy-{arm}'`` / ``PICKBUS_LEASE``): only that service may acquire or take
  over the lease (``pickbus match`` and compose's match profile set it to the strategy), and the arm
  brakes when its token vanishes, whether it took the lease or not.
"""

from __future__ import annotations

import logging
import re
import secrets
import threading
import time
from typing import Callable

from google.protobuf.message import Message

from bridge import limits
from pickbus.bus import keys
from pickbus.bus.counters import Counters
from pickbus.bus.endpoints import undeclare_all
from pickbus.bus.node import Node
from pickbus.log import kv
from pickbus.v1 import robot_pb2 as R

__all__ = ["ArmLease", "HEARTBEAT_MISSES"]

#: heartbeat periods without one after which a heartbeating lease is released
HEARTBEAT_MISSES = 3

_log = logging.getLogger("pickbus.bridge")
#: The form of a lease id: this bridge run's epoch, a dot, the random part.
_LEASE_ID = re.compile(r"^[0-9a-f]{8}\.[0-9a-f]{24}$")
L = R.LeaseRequest


class ArmLease:
    """The lease of one arm. ``on_lost()`` is called (from a bus thread) when the arm must brake: the
    holder's token vanished or a takeover happened."""

    def __init__(self, node: Node, arm: str, counters: Counters, on_lost: Callable[[], None], *,
                 required: bool = False) -> None:
        self.node = node
        self.arm = arm
        self.required = required
        self.reserved = ""
        self._counters = counters
        self._on_lost = on_lost
        self._lock = threading.Lock()
        self._beat = threading.Condition(self._lock)   # the heartbeat watchdog's wake-up
        self._closed = False
        self._heartbeat_ms = 0      # the holder's promised period (0: no heartbeat)
        self._beat_deadline = 0.0   # wall monotonic s by which the next heartbeat must come
        self._beating = False       # the holder's first heartbeat came: its deadline is watched
        self.silent = ""            # the holder whose heartbeat stopped, until it acquires again
        self.holder = ""
        self._id = ""
        self._since_ns = 0
        self._previous = ""
        self._reason = "free"
        self._takeovers = 0
        self._alive: set[str] = set()
        self.epoch = secrets.token_hex(4)   # this bridge run: the prefix of every lease id it grants
        self._pub = node.publisher(keys.LEASE_STATE, R.LeaseState, arm=arm)
        self._watch = node.watch_alive("*", self._on_alive)
        self._q = node.queryable(keys.LEASE, R.LeaseRequest, R.LeaseReply, self.handle, workers=1, arm=arm)
        self._hb = node.subscribe(keys.LEASE_HEARTBEAT, R.LeaseHeartbeat, self._on_heartbeat, queue_size=4, arm=arm)
        self._watchdog = threading.Thread(target=self._watch_heartbeat, name=f"lease-heartbeat-{arm}", daemon=True)
        self._watchdog.start()

    def reserve(self, service: str) -> None:
        """Only ``service`` may hold this lease from now on (``--lease``)."""
        self.reserved = service

    # -- liveliness: renewal -------------------------------------------------------------------
    def _on_alive(self, name: str, alive: bool) -> None:
        with self._lock:
            if alive:
                self._alive.add(name)
                return
            self._alive.discard(name)
            gone = name == self.holder
            if gone:
                self._set("", f"holder {name} gone")
        if gone:
            self._counters.inc("lease_holder_gone")
            _log.warning("lease holder gone: stopping the arm", extra=kv(arm=self.arm, holder=name))
            self._on_lost()
            self.publish()

    # -- heartbeat -------------------------------------------------------------------------------
    def _on_heartbeat(self, hb: R.LeaseHeartbeat) -> None:
        with self._lock:
            if self._heartbeat_ms and self._id and hb.lease_id == self._id:
                self._beat_deadline = time.monotonic() + HEARTBEAT_MISSES * self._heartbeat_ms / 1e3
                if not self._beating:
                    self._beating = True
                    self._beat.notify_all()

    def _arm_heartbeat(self, heartbeat_ms: int) -> None:
        """The new holder's promise (lock held): from now, a heartbeat every ``heartbeat_ms``."""
        self._heartbeat_ms = max(0, int(heartbeat_ms))
        self._beating = False   # watched from its first heartbeat on

    def _watch_heartbeat(self) -> None:
        """Release a heartbeating lease whose heartbeats stopped (waits on its deadline, or for one)."""
        while True:
            with self._lock:
                while not self._closed and not (self._beating and self.holder
                                                and time.monotonic() >= self._beat_deadline):
                    self._beat.wait(max(0.001, self._beat_deadline - time.monotonic())
                                    if self._beating and self.holder else None)
                if self._closed:
                    return
                who, ms = self.holder, HEARTBEAT_MISSES * self._heartbeat_ms
                self._set("", f"holder {who}: no heartbeat for {ms} ms")
                self.silent = who
            self._counters.inc("lease_heartbeat_lost")
            _log.warning("lease holder silent: stopping the arm", extra=kv(arm=self.arm, holder=who, silent_ms=ms))
            self._on_lost()
            self.publish()
            self.node.publish_status_now()

    def _is_alive(self, name: str) -> bool:
        with self._lock:
            if name in self._alive:
                return True
        return name in self.node.live_services(0.5)   # a token declared just now: ask the router

    def _set(self, holder: str, reason: str) -> None:
        """Change the holder (lock held)."""
        self._previous = self.holder
        self.holder = holder
        self._id = f"{self.epoch}.{secrets.token_hex(12)}" if holder else ""
        self._heartbeat_ms = 0   # a new holder says whether it heartbeats (_arm_heartbeat)
        self._beating = False
        self._since_ns = self.node.clock.now_ns() if holder else 0
        self._reason = reason

    # -- requests (the queryable's worker thread) ------------------------------------------------
    def _reply(self, granted: bool, message: str, code: int = R.REFUSAL_NONE, lease_id: str = "") -> R.LeaseReply:
        if not granted and code != R.REFUSAL_NONE:
            self._counters.inc("lease_refused")
        return R.LeaseReply(granted=granted, lease_id=lease_id, holder=self.holder, code=code,  # type: ignore[arg-type]
                            message=message)

    def handle(self, req: R.LeaseRequest) -> R.LeaseReply:
        """Answer one LeaseRequest (see the module docstring)."""
        who = req.holder.strip()
        if req.action == L.QUERY:
            with self._lock:
                return self._reply(False, f"arm {self.arm}: {self._describe()}")
        if not who:
            return self._reply(False, "a lease request needs the asking service's name (holder)", R.MALFORMED)
        if req.action not in (L.ACQUIRE, L.RELEASE, L.TAKEOVER):
            return self._reply(False, f"unknown lease action {int(req.action)}", R.MALFORMED)
        if req.action != L.RELEASE and self.reserved and who != self.reserved:
            return self._reply(False, f"arm {self.arm}'s lease is reserved for {self.reserved} (--lease); "
                                      f"{self._describe()}", R.NOT_LEASE_HOLDER)
        if req.action != L.RELEASE and not self._is_alive(who):
            return self._reply(False, f"{who} has no liveliness token (pickbus/{self.node.cell}/alive/{who}): "
                                      "a lease is renewed by its holder's token", R.NOT_READY)
        lost = False
        with self._lock:
            if req.action == L.ACQUIRE:
                if self.holder and self.holder != who:
                    return self._reply(False, f"arm {self.arm} is held by {self.holder} "
                                              f"(since bus time {self._since_ns * 1e-9:.1f} s); a TAKEOVER takes it "
                                              "deliberately", R.NOT_LEASE_HOLDER)
                if self.holder != who:
                    self._set(who, "acquired")
                    self._counters.inc("lease_acquired")
                self._arm_heartbeat(req.heartbeat_ms)
                if self.silent == who:
                    self.silent = ""
                r = self._reply(True, f"arm {self.arm} leased to {who}", lease_id=self._id)
            elif req.action == L.RELEASE:
                if self.holder != who:
                    return self._reply(False, f"{who} does not hold arm {self.arm}'s lease ({self._describe()})",
                                       R.NOT_LEASE_HOLDER)
                self._set("", f"released by {who}")
                r = self._reply(True, f"arm {self.arm} released")
            else:
                old = self.holder
                if self.silent == who:
                    self.silent = ""
                if old == who:
                    self._arm_heartbeat(req.heartbeat_ms)
                    r = self._reply(True, f"arm {self.arm} already leased to {who}", lease_id=self._id)
                else:
                    self._set(who, f"takeover by {who}" + (f" from {old}" if old else ""))
                    self._takeovers += 1 if old else 0
                    self._counters.inc("lease_takeover")
                    lost = bool(old)
                    self._arm_heartbeat(req.heartbeat_ms)
                    r = self._reply(True, f"arm {self.arm} taken over by {who}" + (f" from {old}" if old else ""),
                                    lease_id=self._id)
        _log.info("lease", extra=kv(arm=self.arm, action=L.Action.Name(req.action), holder=self.holder,
                                    asked_by=who))
        if lost:
            self._on_lost()
        self.publish()
        return r

    def _describe(self) -> str:
        return f"held by {self.holder}" if self.holder else "free"

    # -- commands (the intake thread) ------------------------------------------------------------
    def check(self, cmd: Message) -> limits.Verdict:
        """OK when ``cmd`` may run under the lease; NOT_LEASE_HOLDER naming the holder otherwise."""
        if isinstance(cmd, R.StopCommand):
            return limits.OK          # safety first: anyone may brake the arm
        lease = str(getattr(cmd, "lease", ""))
        with self._lock:
            holder, lid = self.holder, self._id
        if lease and lease != lid and _LEASE_ID.match(lease) and not lease.startswith(self.epoch + "."):
            self._counters.inc("lease_stale")
            what = f"held by {holder}" if holder else "free"
            return limits.Verdict(R.NOT_LEASE_HOLDER, f"arm {self.arm}: the lease this command carries is not from "
                                                      f"this bridge run (it restarted since; the lease is {what} "
                                                      "now): acquire it again")
        if not holder:
            if lease:    # a lease that is no longer valid (released, its holder gone)
                return limits.Verdict(R.NOT_LEASE_HOLDER, f"arm {self.arm}'s lease is free: the lease this command "
                                                          "carries was released; acquire it again")
            if self.required:
                return limits.Verdict(R.NOT_LEASE_HOLDER, f"arm {self.arm} needs a lease: acquire it on "
                                                          f"robot/{self.arm}/lease first")
            return limits.OK
        if lease == lid:
            return limits.OK
        what = "carries no lease" if not lease else "carries another lease (taken over or released)"
        return limits.Verdict(R.NOT_LEASE_HOLDER, f"arm {self.arm} is leased by {holder}; this command {what}")

    # -- state -------------------------------------------------------------------------------------
    def publish(self) -> None:
        """Put the current LeaseState (every change, and the bridge's 1 Hz status tick)."""
        with self._lock:
            msg = R.LeaseState(holder=self.holder, since_ns=self._since_ns, previous_holder=self._previous,
                               reason=self._reason, takeovers=self._takeovers)
        self._pub.put(msg)

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._beat.notify_all()
        undeclare_all((self._q, self._watch, self._hb))
