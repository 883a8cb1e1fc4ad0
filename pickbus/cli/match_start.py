"""``pickbus match-start [--duration 240] [--in S]``: an operator starts a match on a real cell.

A real cell has no sim clock, so there is no sim t = 0 to start from: the bus clock is wall time,
and a match starts from a ``MatchStart`` message (``pickbus/<cell>/match/start``): ``start_ns`` on
the bus clock (now, or ``--in`` seconds from now), ``duration_s``, ``started_by``. It is latched:
republished once a second (bus time) until the match ends, so a service that joins late (a
restarted strategy) has it within a second. The gateway stamps joint states and ``pickbus camera``
stamps images on the same clock (wall time at the moment the state was read / the frame grabbed),
so every stamp of the cell and the match's start and end are on one clock.

Another ``MatchStart`` already on the bus (a referee's, or a second operator) is a refusal unless
``--force``. The process exits 0 at the match's end (``--hold``: keeps publishing until stopped),
and on SIGTERM / Ctrl-C. It is a service: liveliness token, status (phase ``waiting`` |
``running`` | ``ended``).
"""

from __future__ import annotations

import argparse
import dataclasses

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.log import kv
from pickbus.service import ServiceRuntime
from pickbus.settings import ServiceSettings, setting
from pickbus.v1 import common_pb2, match_pb2

HELP = "Start a match on a wall-clock cell: publish MatchStart (latched, 1 Hz) with its start time and duration."

__all__ = ["HELP", "add_arguments", "run", "start_message", "phase_at"]


@dataclasses.dataclass(frozen=True)
class MatchStartSettings(ServiceSettings):
    """duration: the match length, s. delay: s from now (bus clock) to the start. by: started_by."""

    duration: float = setting(240.0, "match length, s", env="PICKBUS_DURATION", low=0.0)
    delay: float = setting(0.0, "start S seconds from now (bus clock; default at once)", flag="--in", metavar="S",
                           low=0.0)
    by: str = setting("operator", "started_by in the message")
    force: bool = setting(False, "start even if a MatchStart is already on the bus")
    hold: bool = setting(False, "keep publishing after the match's end, until stopped")


#: the settings this verb reads (``pickbus config``)
SETTINGS = MatchStartSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    MatchStartSettings.add_arguments(parser)


def start_message(start_ns: int, duration_s: float, by: str) -> match_pb2.MatchStart:
    """The ``MatchStart`` for a match from ``start_ns`` (bus clock, ns) lasting ``duration_s`` s."""
    return match_pb2.MatchStart(start_ns=int(start_ns), duration_s=float(duration_s), started_by=by)


def phase_at(now_ns: int, start_ns: int, duration_s: float) -> str:
    """``waiting`` before the start, ``running`` during the match, ``ended`` after it."""
    if now_ns < start_ns:
        return "waiting"
    return "running" if now_ns < start_ns + int(duration_s * 1e9) else "ended"


def _already_started(node: Node, wait_s: float = 1.5) -> match_pb2.MatchStart | None:
    """A MatchStart some other publisher has on the bus (latched: it comes within a second)."""
    sub = node.subscribe(keys.MATCH_START, match_pb2.MatchStart, queue_size=2)
    try:
        return sub.recv(timeout_s=wait_s)
    except BusTimeout:
        return None


def run(ns: argparse.Namespace) -> int:
    args = MatchStartSettings.from_args(ns)
    if not args.duration > 0:
        raise SystemExit("pickbus match-start: --duration must be > 0 s")
    phase_now = ["starting"]
    runtime: list[ServiceRuntime] = []

    def status() -> common_pb2.ServiceStatus:
        if not runtime:  # asked before the runtime exists
            return common_pb2.ServiceStatus(service="match-start", state=common_pb2.ServiceStatus.STARTING)
        return runtime[0].node.status_message(phase=phase_now[0])

    with ServiceRuntime("match-start", args, status_fn=status) as rt:
        runtime.append(rt)
        clock = rt.node.clock
        other = _already_started(rt.node)
        if other is not None and not args.force:
            end_s = (other.start_ns * 1e-9 + other.duration_s) - clock.now()
            rt.log.error("a match is already started on this cell (--force to start another)",
                         extra=kv(started_by=other.started_by, start_ns=other.start_ns, ends_in_s=round(end_s, 1)))
            return 3
        start_ns = clock.now_ns() + int(round(args.delay * 1e9))
        msg = start_message(start_ns, args.duration, args.by)
        pub = rt.node.publisher(keys.MATCH_START, match_pb2.MatchStart)
        rt.log.info("match start", extra=kv(start_ns=start_ns, duration_s=args.duration, started_by=args.by,
                                            clock=clock.source, in_s=args.delay))
        period = keys.MATCH_START.period_s
        phase = ""
        while not rt.stop.is_set():
            now = clock.now_ns()
            new = phase_at(now, start_ns, args.duration)
            if new != phase:
                rt.log.info(f"{phase or 'starting'} -> {new}", extra=kv(phase_from=phase, phase_to=new))
                phase = phase_now[0] = new
                rt.node.publish_status_now()
            if phase == "ended" and not args.hold:
                break
            msg.header.stamp_ns = 0   # the publisher stamps it with the bus clock now
            pub.put(msg)
            end_ns = start_ns + int(args.duration * 1e9)
            nxt = now * 1e-9 + period
            if phase != "ended":
                nxt = min(nxt, (start_ns if phase == "waiting" else end_ns) * 1e-9)
            clock.sleep_until(nxt, wall_timeout_s=period)
        pub.put(msg)   # the last one, so a recorder has it at the end too
    return 0
