"""The gaps of a recording: which services it lost sight of, and for how long.

Input: the liveliness tokens of the cell (``pickbus/<cell>/alive/*``). Output: ``recorder/gap``
(:data:`pickbus.bus.keys.RECORDING_GAP`, a RecordingGap) when a service's token vanishes (``end_ns``
0) and again when it returns (``end_ns``, ``wall_s``). The recorder records its own puts like any
other sample, so the file holds each gap on its own channel beside the streams that stopped. A
recorder behind a cut link sees every service of the far host vanish at once (Zenoh drops their
tokens when the link closes) and return when the link does; the streams' ``sequence_gaps``
metadata then says how many samples of each were missed.

Times: ``start_ns``/``end_ns`` are the recorder's receive clock (sim time under a sim clock: it
stops while the sim's clock cannot reach the recorder, so ``wall_s`` says how long the gap was).
A service that leaves and never returns (the end of a match) is only an open gap.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Callable

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.log import kv
from pickbus.v1 import common_pb2

__all__ = ["GapMarker"]

_log = logging.getLogger("pickbus.recorder")


class GapMarker:
    """Publishes a RecordingGap per vanished (and returned) service token; ``now_ns()`` is the
    recording's clock. ``gaps`` counts the closed ones (the recorder's status)."""

    def __init__(self, node: Node, now_ns: Callable[[], int]) -> None:
        self._now_ns = now_ns
        self._lock = threading.Lock()
        self._gone: dict[str, tuple[int, float]] = {}   # service -> (recording ns, wall monotonic s)
        self._seen: set[str] = set()
        self.gaps = 0
        self._pub = node.publisher(keys.RECORDING_GAP, common_pb2.RecordingGap)
        self._self = node.service
        self._watch = node.watch_alive("*", self._on_alive)

    def _on_alive(self, service: str, alive: bool) -> None:
        if service == self._self:
            return
        t, wall = max(0, self._now_ns()), time.monotonic()   # < 0: the time source is not known yet
        with self._lock:
            if not alive:
                if service not in self._seen or service in self._gone:
                    return
                self._gone[service] = (t, wall)
                msg = common_pb2.RecordingGap(service=service, start_ns=t)
            else:
                self._seen.add(service)
                began = self._gone.pop(service, None)
                if began is None:
                    return
                self.gaps += 1
                msg = common_pb2.RecordingGap(service=service, start_ns=began[0], end_ns=max(t, began[0]),
                                              wall_s=round(wall - began[1], 3))
        msg.header.stamp_ns = t
        if msg.end_ns:
            _log.warning("gap in the recording", extra=kv(service=service, wall_s=msg.wall_s))
        else:
            _log.warning("service out of sight", extra=kv(service=service))
        self._pub.put(msg)

    def close(self) -> None:
        try:
            self._watch.undeclare()
        except Exception:
            pass
