"""``pickbus play --lockstep SERVICE...``: the player as the lockstep coordinator of a re-run.

A service re-run against a recording (``--replace perception`` with a live perception) sees every
replayed message, whatever the machine's load, when both run on lockstep time: the player plays the
part the sim plays in a match (:mod:`bridge.sim.lockstep`, the coordinator; the participants run
:mod:`pickbus.bus.lockstep`, ``PICKBUS_CLOCK=lockstep`` with their names in
``PICKBUS_LOCKSTEP_PARTICIPANTS``). Bus time is the recording's: a message's tick is its log time
(the recorder's bus clock when it took the message), or its header stamp where that is later by
less than :data:`MAX_AHEAD_NS` (a sim's image stamped as it was rendered, taken a moment later by
a recorder whose clock lagged); a stamp further ahead is of another clock (a status stamped in wall
time before sim time started) and is not used. The recorded lockstep protocol itself
(``pickbus/<cell>/lockstep/**``) is not replayed: the player is the coordinator now.

Per message, in log order: the ticks a participant's deadline (or the coordinator's heartbeat)
asks for before the message's stamp are released first; then the message is published, and if it
is a key a participant waits on (its Done marker's ``wake_on``) the tick is released and the player
waits until every participant is done with it. Ticks only increase: a message stamped at or before
the last tick is released at the next nanosecond (a participant is delivered every sample stamped
before the tick it is released, and the coordinator's own stamped at it). At the end one more tick
delivers what the participants sent at the last one. ``--rate`` does not apply: the replay runs
as fast as the participants take it. A participant that stops answering is dropped after
``--lockstep-grace`` wall seconds, as in a match.
"""

from __future__ import annotations

import logging
import threading

from bridge.sim.lockstep import LockstepCoordinator
from pickbus.bus.node import Node
from pickbus.bus.wire import has_header, read_header
from pickbus.errors import PickbusError
from pickbus.log import kv

__all__ = ["LockstepPlay", "LockstepJoinError", "header_stamp_ns", "tick_for", "MAX_AHEAD_NS"]

#: a header stamp later than its message's log time by more than this (ns) is not bus time
MAX_AHEAD_NS = 1_000_000_000

_log = logging.getLogger("pickbus.player")


def tick_for(log_ns: int, stamp_ns: int) -> int:
    """The bus time (ns) of a message logged at ``log_ns`` with header stamp ``stamp_ns`` (0: none):
    the later of the two, unless the stamp is more than :data:`MAX_AHEAD_NS` ahead (another clock's)."""
    return max(log_ns, stamp_ns) if stamp_ns - log_ns <= MAX_AHEAD_NS else log_ns


class LockstepJoinError(PickbusError):
    """The participants named with ``--lockstep`` did not all join in time (their names listed)."""


def header_stamp_ns(type_name: str, data: bytes) -> int:
    """The ``header.stamp_ns`` of serialized ``data`` of full type ``type_name``, read without decoding
    the rest (a megabyte image is not parsed to be timed); 0 if the type has no header or the bytes
    are malformed."""
    return read_header(data)[1] if has_header(type_name) else 0


class LockstepPlay:
    """The barrier of one replay: ``participants`` (service names) must join before the first message."""

    def __init__(self, node: Node, participants: tuple[str, ...], grace_s: float) -> None:
        self.node = node
        self.coordinator = LockstepCoordinator(node, participants, grace_s=grace_s)
        self.tick_ns = 0

    def join(self, stop: threading.Event, timeout_s: float) -> bool:
        """Wait (wall ``timeout_s``) until every participant has said it is here."""
        return self.coordinator.wait_joined(stop, timeout_s)

    def before(self, log_ns: int, stamp_ns: int, stop: threading.Event) -> None:
        """Release the ticks that come due before a message logged at ``log_ns`` with header stamp
        ``stamp_ns`` (a participant's deadline, the heartbeat), then set the bus time for its publication."""
        t = tick_for(log_ns, stamp_ns)
        c = self.coordinator
        while not stop.is_set() and self.tick_ns < c.next_due_ns < t:
            self._release(c.next_due_ns, stop)
        self.tick_ns = max(t, self.tick_ns + 1)
        self.node.clock.update(self.tick_ns)

    def after(self, key: str, stop: threading.Event) -> None:
        """``key`` was published at the current tick: release it if a participant waits on it."""
        self.node.note_sent(key)
        c = self.coordinator
        if c.due(self.tick_ns):
            c.release(self.tick_ns, stop)

    def finish(self, stop: threading.Event) -> dict[str, object]:
        """One more tick (what the participants sent at the last one reaches the others); the summary."""
        self._release(self.tick_ns + 1, stop)
        s = self.coordinator.summary()
        _log.info("lockstep summary", extra=kv(**s))
        return s

    def _release(self, t_ns: int, stop: threading.Event) -> None:
        self.tick_ns = t_ns
        self.node.clock.update(t_ns)
        self.coordinator.due(t_ns)   # counts why it was due; released either way
        self.coordinator.release(t_ns, stop)
