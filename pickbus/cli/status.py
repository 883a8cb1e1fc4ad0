"""``pickbus status [--json] [--watch]``: every live service of a cell and how it is doing.

One row per liveliness token (``pickbus/<cell>/alive/<service>``: the service is on the bus), with
the latest ``ServiceStatus`` it published on ``pickbus/<cell>/<service>/status`` (once a wall
second): host, pid, version, uptime (wall s), state (STARTING, RUNNING, DEGRADED, ...) and why when
it is not RUNNING, phase, message rates in and out (per wall second over its last status period),
drops (queue overflows), decode errors (``decode_error`` + ``wrong_type`` + ``bad_encoding``),
restarts (by its launcher's restart policy) and the last error. A token without a status (a
client such as ``pickbus match``'s watcher) shows state ``-``.

Under lockstep time a second table lists the barrier's participants (from the sim's
``lockstep/state``): in the barrier or dropped, the tick each is done with, and what the clock waits
for it for ("busy at this tick", "a reply on its way").
``--json``: one object ``{"cell": ..., "services": [row, ...], "lockstep": {...} | null}`` (with every counter); ``--watch``:
refresh every ``--interval`` s until Ctrl-C (with ``--json``, one object per line).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import threading
import time
from typing import Any

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.v1 import common_pb2, lockstep_pb2

__all__ = ["HELP", "add_arguments", "run", "rows", "table"]

HELP = "Every live service of a cell: host, pid, version, uptime, state, rates, drops, restarts, last error."

_DECODE = ("decode_error", "wrong_type", "bad_encoding")
_State = common_pb2.ServiceStatus.State


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="one JSON object (per refresh with --watch)")
    parser.add_argument("--watch", action="store_true", help="refresh until Ctrl-C")
    parser.add_argument("--interval", type=float, default=1.0, help="--watch refresh period, wall s")
    parser.add_argument("--timeout", type=float, default=1.5,
                        help="wall s to listen for statuses before the first listing (they come once a second)")
    parser.add_argument("--cell", default=None, help="cell name (env PICKBUS_CELL, default 'default')")
    parser.add_argument("--router", default=None, help="router endpoint(s) (env PICKBUS_ROUTER)")


class _Latest:
    """The latest ServiceStatus per service and when it arrived (wall monotonic s)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.by_name: dict[str, tuple[common_pb2.ServiceStatus, float]] = {}

    def on_status(self, msg: common_pb2.ServiceStatus) -> None:
        with self._lock:
            self.by_name[msg.service] = (msg, time.monotonic())

    def get(self, name: str) -> tuple[common_pb2.ServiceStatus, float] | None:
        with self._lock:
            return self.by_name.get(name)

    lockstep: lockstep_pb2.LockstepState | None = None

    def on_lockstep(self, msg: lockstep_pb2.LockstepState) -> None:
        self.lockstep = msg


def lockstep_view(st: lockstep_pb2.LockstepState | None) -> dict[str, Any] | None:
    """The barrier as a JSON object (None when the cell is not under lockstep time)."""
    if st is None:
        return None
    return {"tick_s": round(st.tick_ns * 1e-9, 3), "releases": st.releases, "steps": st.steps, "grace_s": st.grace_s,
            "participants": [{"name": p.participant, "in_barrier": p.in_barrier,
                              "done_tick_s": round(p.done_tick_ns * 1e-9, 3), "holding_for": p.holding_for,
                              "dropped": p.dropped} for p in st.participants]}


def lockstep_table(view: dict[str, Any] | None) -> str:
    """The barrier's participants as text ("" when not under lockstep time)."""
    if view is None:
        return ""
    lines = [f"lockstep: sim time {view['tick_s']} s, {view['releases']} releases over {view['steps']} steps "
             f"(grace {view['grace_s']} s)", f"{'PARTICIPANT':<18} {'BARRIER':<8} {'DONE AT':<9} HOLDS THE CLOCK FOR"]
    for p in view["participants"]:
        state = "in" if p["in_barrier"] else f"dropped x{p['dropped']}"
        lines.append(f"{p['name']:<18} {state:<8} {p['done_tick_s']:<9} {p['holding_for'] or '-'}")
    return "\n".join(lines)


def _row(name: str, cell: str, seen: tuple[common_pb2.ServiceStatus, float] | None) -> dict[str, Any]:
    row: dict[str, Any] = {"name": name, "cell": cell}
    if seen is None:
        return {**row, "state": "-", "status_age_s": None}
    st, t = seen
    counters = {c.name: int(c.value) for c in st.counters}
    return {**row, "host": st.host, "pid": st.pid or None, "version": st.version, "uptime_s": round(st.uptime_s, 1),
            "state": _State.Name(st.state), "state_reason": st.state_reason, "phase": st.phase,
            "rate_in_hz": round(st.rate_in_hz, 2), "rate_out_hz": round(st.rate_out_hz, 2),
            "received": counters.get("received", 0), "published": counters.get("published", 0),
            "dropped": counters.get("dropped", 0), "decode_errors": sum(counters.get(k, 0) for k in _DECODE),
            "restarts": st.restarts, "last_error": st.last_error, "status_age_s": round(time.monotonic() - t, 1),
            "counters": counters, **({"bridge_kind": st.bridge_kind} if st.bridge_kind else {})}


def rows(live: list[str], latest: _Latest, cell: str) -> list[dict[str, Any]]:
    """One row per live service, joined with its latest status."""
    return [_row(n, cell, latest.get(n)) for n in live]


def _uptime(s: Any) -> str:
    if not isinstance(s, (int, float)):
        return "-"
    s = int(s)
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else (f"{s // 60}m{s % 60:02d}s" if s >= 60 else f"{s}s")


_COLUMNS = (("NAME", 18), ("CELL", 10), ("HOST", 12), ("PID", 7), ("VERSION", 8), ("UPTIME", 7), ("STATE", 9),
            ("PHASE", 14), ("IN/s", 7), ("OUT/s", 7), ("DROPS", 6), ("DECERR", 6), ("RESTARTS", 8))


def table(listing: list[dict[str, Any]]) -> str:
    """The text table: one line per service, then the reason for any state that is not RUNNING."""
    lines = [" ".join(f"{h:<{w}}" for h, w in _COLUMNS) + " LAST ERROR"]
    for r in listing:
        vals = (r["name"], r["cell"], r.get("host") or "-", r.get("pid") or "-", r.get("version") or "-",
                _uptime(r.get("uptime_s")), r["state"], r.get("phase") or "-", r.get("rate_in_hz", "-"),
                r.get("rate_out_hz", "-"), r.get("dropped", "-"), r.get("decode_errors", "-"), r.get("restarts", "-"))
        line = " ".join(f"{str(v)[:w]:<{w}}" for v, (_, w) in zip(vals, _COLUMNS))
        lines.append(f"{line} {r.get('last_error') or '-'}")
        if r.get("state_reason"):
            lines.append(f"  {r['name']}: {r['state']}: {r['state_reason']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    cfg = BusConfig.from_env(cell=args.cell, connect=args.router)
    latest = _Latest()
    with Node(f"status-{os.getpid()}", cfg, clock=False, liveliness=False) as node:
        node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, latest.on_status, service="*")
        node.subscribe(keys.LOCKSTEP_STATE, lockstep_pb2.LockstepState, latest.on_lockstep)
        time.sleep(max(0.0, args.timeout))
        try:
            while True:
                t0 = time.monotonic()
                listing = rows(node.live_services(), latest, cfg.cell)
                if args.json:
                    print(json.dumps({"cell": cfg.cell, "services": listing, "lockstep": lockstep_view(latest.lockstep)}),
                          flush=True)
                else:
                    if args.watch and sys.stdout.isatty():
                        sys.stdout.write("\x1b[H\x1b[2J")
                    print(table(listing), flush=True)
                    extra = lockstep_table(lockstep_view(latest.lockstep))
                    if extra:
                        print(extra, flush=True)
                if not args.watch:
                    return 0
                time.sleep(max(0.0, args.interval - (time.monotonic() - t0)))
                if not args.json:
                    print(flush=True)
        except KeyboardInterrupt:
            return 0
