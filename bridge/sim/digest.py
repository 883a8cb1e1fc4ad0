"""The command digest: one hash of every arm and gripper command a sim took, in order, with the sim
time it took each at (``command_hash`` in ``pickbus match``'s result and the sim's last log line),
up to the match's end (``PICKBUS_DURATION``).

Two matches whose digests agree sent the same commands at the same sim times: the strongest
check that they played the same match. Command ids, leases and the header's wall-clock time and
sequence number are left out (they differ from run to run without changing what the arm does).
"""

from __future__ import annotations

import hashlib
from typing import Callable

from google.protobuf.message import Message

__all__ = ["CommandDigest"]


class CommandDigest:
    """SHA-256 over (sim time ns, arm, type, command without ids, lease or wall time)."""

    def __init__(self, now_ns: Callable[[], int], log_path: str = "", until_ns: int = 0) -> None:
        self._now_ns = now_ns
        #: commands taken after this sim time (the match's end: the stops of a shutdown, timed by
        #: signals) are not counted; 0: all
        self.until_ns = until_ns
        self._h = hashlib.sha256()
        self.commands = 0
        #: ``PICKBUS_COMMAND_LOG``: one line per command (sim ns, arm, type, its hash), to find where
        #: two runs part
        self._log = open(log_path, "w", encoding="utf-8") if log_path else None

    def taker(self, arm: str) -> Callable[[Message], None]:
        """The ``ArmChannel.on_command`` hook of ``arm``."""
        return lambda cmd: self.add(arm, cmd)

    def add(self, arm: str, cmd: Message) -> None:
        if self.until_ns and self._now_ns() > self.until_ns:
            return
        c = type(cmd)()
        c.CopyFrom(cmd)
        for name in ("command_id", "lease"):
            if name in c.DESCRIPTOR.fields_by_name:
                c.ClearField(name)
        if "header" in c.DESCRIPTOR.fields_by_name:
            h = getattr(c, "header")
            h.wall_ns = 0
            h.seq = 0
        self._h.update(f"{self._now_ns()}|{arm}|{c.DESCRIPTOR.full_name}|".encode())
        body = c.SerializeToString(deterministic=True)
        self._h.update(body)
        self.commands += 1
        if self._log is not None:
            self._log.write(f"{self._now_ns()} {arm} {c.DESCRIPTOR.name} {hashlib.sha256(body).hexdigest()[:12]} "
                            f"{str(c).replace(chr(10), ' ')[:300]}\n")
            self._log.flush()

    def hexdigest(self) -> str:
        return self._h.hexdigest()
