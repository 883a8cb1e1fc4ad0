"""The player's own arm lease: a replay onto a live bridge commands the arm as ``player``.

A recorded command carries, in its ``lease`` field, the lease id its client held while it was
recorded. A live bridge never granted that id (a lease id starts with the bridge run's epoch,
``bridge/lease.py``), so it refuses the command ``NOT_LEASE_HOLDER`` ("not from this bridge run").
For every replayed key that is an arm's command (``pickbus/<cell>/robot/<arm>/<key>`` whose message
type has a ``lease`` field: joint target, trajectory, stream, stop, gripper command, recover),
:class:`ReplayLease`:

- before the first message, acquires that arm's lease under the player's own identity (its node
  name, ``player`` unless ``--name``; its own liveliness token renews the lease, its own credentials
  under ``secure``). Refused (another client holds the arm, a lease reserved with ``--lease``): the
  replay does not start (:class:`ReplayLeaseError`, ``pickbus play`` exits 3). Unanswered (no bridge
  serves that arm's lease: a replay onto a bus with no robot, for a replaced service's inputs): the
  arm's commands play as recorded, nobody checks their lease (a warning, the arm listed in
  ``replay_lease_no_bridge``).
- rewrites the ``lease`` field of every command it plays to the lease it holds (decoded, set,
  encoded again; everything else, ids and headers included, as recorded; the file is not changed),
  counted ``relayed_lease``. A stop carries it too (a stop needs none: safety first).
- keeps it: when the lease is lost mid-replay (a bridge restart or a takeover, seen on
  ``lease_state``: :class:`pickbus.client.lease.Lease` drops the id), the next command acquires it
  again (``lease_reacquired``); if that is refused, the command goes out with the last lease held
  and the bridge's refusal is counted like any other (``lease_reacquire_refused``).
- counts the bridge's answers to the commands it played (``answered``, ``accepted``, ``refused``
  by code), and at the end waits up to ``drain_s`` for the outstanding answers (so the release does
  not overtake the last commands), then releases the lease.

``--no-lease`` plays the commands as recorded (a bridge that needs no lease and ignores them).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from google.protobuf.message import Message

from pickbus.bus import keys
from pickbus.bus.endpoints import undeclare_all
from pickbus.bus.node import Node
from pickbus.bus.wire import message_class
from pickbus.client.lease import Lease, LeaseError, lease_for
from pickbus.errors import CodedError, PickbusError
from pickbus.log import kv
from pickbus.v1 import robot_pb2 as R

__all__ = ["ReplayLease", "ReplayLeaseError", "LeaseStats", "command_arm"]

_log = logging.getLogger("pickbus.player")
#: after a refused re-acquire, wall seconds before the next try (the publishing thread must not
#: spend a lease query on every command while another client holds the arm)
RETRY_S = 1.0


class ReplayLeaseError(CodedError):
    """The player could not take an arm's lease for a replay (``code``: the bridge's RefusalCode name)."""


def command_arm(topic: str, type_name: str) -> str:
    """The arm of a command key (``pickbus/<cell>/robot/<arm>/<command>`` carrying a message with a
    ``lease`` field), else ``""``."""
    p = keys.split_key(topic)
    if p is None or p.service != "robot" or "/" not in p.topic:
        return ""
    cls = message_class(type_name)
    if cls is None or "lease" not in cls.DESCRIPTOR.fields_by_name:
        return ""
    return p.topic.split("/", 1)[0]


@dataclass
class LeaseStats:
    """What the player did to the commands it played and what the bridges answered."""

    relayed_lease: int = 0
    lease_reacquired: int = 0
    lease_reacquire_refused: int = 0
    answered: int = 0
    accepted: int = 0
    refused: collections.Counter[str] = field(default_factory=collections.Counter)
    no_bridge: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {"replay_relayed_lease": self.relayed_lease, "replay_lease_reacquired": self.lease_reacquired,
                "replay_lease_no_bridge": list(self.no_bridge),
                "replay_lease_reacquire_refused": self.lease_reacquire_refused,
                "replay_commands_answered": self.answered, "replay_commands_accepted": self.accepted,
                "replay_commands_refused": dict(self.refused)}


class ReplayLease:
    """The leases of the arms a replay commands (see the module docstring). ``channels``: channel
    id -> (remapped key, full type name) of the selected channels."""

    def __init__(self, node: Node, channels: dict[int, tuple[str, str]], *, drain_s: float = 5.0) -> None:
        self.node = node
        self.drain_s = drain_s
        self.stats = LeaseStats()
        self._arm_of: dict[int, str] = {}
        self._cls: dict[int, type[Message]] = {}
        for cid, (topic, type_name) in channels.items():
            arm = command_arm(topic, type_name)
            cls = message_class(type_name)
            if arm and cls is not None:
                self._arm_of[cid] = arm
                self._cls[cid] = cls
        self.arms = sorted(set(self._arm_of.values()))
        self.leases: dict[str, Lease] = {}
        self._last: dict[str, str] = {}
        self._retry_at: dict[str, float] = {}
        self._cond = threading.Condition()
        self._pending: set[tuple[str, int]] = set()
        self._sent: set[tuple[str, int]] = set()   # a stream's targets share one id: answered once
        self._subs = [node.subscribe(keys.COMMAND_RESULT, R.CommandResult, self._on_result, arm=a, queue_size=1)
                      for a in self.arms]

    def acquire(self) -> None:
        """Take the lease of every commanded arm; ReplayLeaseError when a bridge refuses it."""
        for arm in self.arms:
            lease = lease_for(self.node, arm)
            try:
                self._last[arm] = lease.acquire()
            except LeaseError as exc:
                self.release()
                raise ReplayLeaseError(exc.code, f"arm {arm}: {exc.message} (pickbus play --no-lease plays the "
                                                 "commands as recorded)") from None
            except PickbusError as exc:   # no bridge answers the lease queryable: nobody checks a lease
                _log.warning("no bridge answers the lease: its commands play as recorded",
                             extra=kv(arm=arm, reason=str(exc)))
                self.stats.no_bridge.append(arm)
                self._arm_of = {c: a for c, a in self._arm_of.items() if a != arm}
                continue
            self.leases[arm] = lease
            _log.info("replay lease held", extra=kv(arm=arm, holder=self.node.service))

    def handles(self, cid: int) -> bool:
        return cid in self._arm_of

    def _lease_id(self, arm: str) -> str:
        lease = self.leases[arm]
        lid = lease.id
        if lid:
            return lid
        now = time.monotonic()
        if now < self._retry_at.get(arm, 0.0):
            return self._last[arm]
        try:   # lost (a bridge restart, a takeover): ask again
            lid = lease.acquire()
        except PickbusError as exc:
            self._retry_at[arm] = now + RETRY_S
            self.stats.lease_reacquire_refused += 1
            _log.warning("replay lease refused", extra=kv(arm=arm, reason=str(exc)))
            return self._last[arm]
        self.stats.lease_reacquired += 1
        self._last[arm] = lid
        return lid

    def rewrite(self, cid: int, data: bytes) -> bytes:
        """The recorded command ``data`` of channel ``cid`` with the lease the player holds."""
        arm = self._arm_of[cid]
        msg = self._cls[cid].FromString(data)
        msg.lease = self._lease_id(arm)  # type: ignore[attr-defined]
        self.stats.relayed_lease += 1
        key = (msg.DESCRIPTOR.full_name, int(msg.command_id))  # type: ignore[attr-defined]
        with self._cond:
            if key not in self._sent:
                self._sent.add(key)
                self._pending.add(key)
        return msg.SerializeToString()

    def _on_result(self, r: R.CommandResult) -> None:
        with self._cond:
            key = (r.command_type, r.command_id)
            if key not in self._pending:
                return   # not one this replay sent (or its answer came twice)
            self._pending.discard(key)
            self.stats.answered += 1
            if r.accepted:
                self.stats.accepted += 1
            else:
                self.stats.refused[R.RefusalCode.Name(r.code)] += 1
            self._cond.notify_all()

    def drain(self) -> int:
        """Wait up to ``drain_s`` for the answers to the commands played; how many are still unanswered
        (a stream's targets after its first are never answered: docs/reference/bus.md, Commands and refusals)."""
        deadline = time.monotonic() + self.drain_s
        with self._cond:
            while self._pending and time.monotonic() < deadline:
                self._cond.wait(max(0.01, deadline - time.monotonic()))
            return len(self._pending)

    def release(self) -> None:
        """Give every lease back (the arms go on with what they were told)."""
        for arm, lease in self.leases.items():
            try:
                lease.release()
            except PickbusError as exc:
                _log.warning("replay lease release failed", extra=kv(arm=arm, reason=str(exc)))
        self.leases.clear()

    def close(self) -> None:
        undeclare_all(self._subs)
