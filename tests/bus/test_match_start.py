"""``pickbus match-start``: the operator's match start on a wall-clock cell (no sim clock).

MatchStart on the bus clock (wall time here, as on a real cell), latched: republished once a
second so a late subscriber has it at once; a second start while one is on the bus is refused;
the process ends by itself at the match's end. (The phase at a time: tests/unit/test_match_start.py.)
"""

from __future__ import annotations

import subprocess
import sys
import time

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.testing.procs import proc_env, start_proc
from pickbus.v1 import match_pb2


def test_match_start_is_latched_on_the_bus_clock_and_refuses_a_second(bus: BusConfig) -> None:
    cmd = [sys.executable, "-m", "pickbus.cli.main", "match-start"]
    t0 = time.time_ns()
    proc = start_proc("match-start", cmd + ["--duration", "6"], env=proc_env(bus))
    try:
        with Node("match-start-test", bus, clock=False) as node:
            sub = node.subscribe(keys.MATCH_START, match_pb2.MatchStart, queue_size=16)
            m = sub.recv(timeout_s=30.0)
            assert m.duration_s == 6.0 and m.started_by == "operator"
            assert t0 <= m.start_ns <= time.time_ns(), "the start is on the bus clock: wall time on this cell"
            assert sub.recv(timeout_s=5.0).start_ns == m.start_ns, "republished (latched)"
            with Node("late-joiner", bus, clock=False) as late:
                s2 = late.subscribe(keys.MATCH_START, match_pb2.MatchStart)
                assert s2.recv(timeout_s=3.0).start_ns == m.start_ns, "a late subscriber has it within a second"
            second = subprocess.run(cmd + ["--duration", "6"], env=proc_env(bus), capture_output=True, text=True,
                                    timeout=60)
            assert second.returncode == 3 and "already started" in second.stderr
            assert proc.popen.wait(60) == 0, "ends by itself at the match's end"
            assert "running -> ended" in proc.log()
    finally:
        proc.stop()
