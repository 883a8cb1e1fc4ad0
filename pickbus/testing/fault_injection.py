"""Faults injected into a running match (:class:`~pickbus.testing.match_runner.MatchProcess`),
for the fault-tolerance tests and ``pickbus bench faults``, and what the recording shows of them.

:data:`FAULTS` is the one registry of the faults: ``kill`` (SIGKILL a service's process group;
the launcher's restart policy brings it back), ``stop`` (SIGSTOP for 3 s, then SIGCONT) and
``lossy`` (perception swapped for one whose camera link drops frames). :func:`inject` injects one
and returns, once the service is back, a :class:`FaultResult` judged by an
:class:`~pickbus.testing.observer.Observer`: recovery time, who reported DEGRADED meanwhile, the
arm braked and held while the strategy was gone, joint-limit violations. :func:`recorded_statuses`
reads the services' statuses from the match's recording folder, :func:`fault_visible` says whether
a fault shows there (a gap, or for a kill a status from a new pid).
"""

from __future__ import annotations

import os
import signal
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pickbus.launch.control import request
from pickbus.testing.match_runner import MatchProcess
from pickbus.testing.observer import TEAM, Observer
from pickbus.v1 import common_pb2

__all__ = ["Fault", "FAULTS", "BUS_NAME", "FaultResult", "inject", "recorded_statuses", "gap_visible",
           "restarted_in", "fault_visible", "gap_in"]


@dataclass(frozen=True)
class Fault:
    """One fault: ``kind`` kill | stop | lossy; ``service`` it hits (stack name); what it does."""

    kind: str
    service: str
    doc: str


#: name -> fault. The one registry of the faults the bench and the test suite inject.
FAULTS: dict[str, Fault] = {
    "kill-perception": Fault("kill", f"perception-{TEAM}", "SIGKILL perception"),
    "kill-kinematics": Fault("kill", "kinematics", "SIGKILL kinematics"),
    "kill-gripper": Fault("kill", "gripper", "SIGKILL the gripper service"),
    "kill-strategy": Fault("kill", f"strategy-{TEAM}", "SIGKILL the strategy (the bridge brakes and holds)"),
    "kill-recorder": Fault("kill", "recorder", "SIGKILL the recorder (a new file from its restart)"),
    "kill-referee": Fault("kill", "referee", "SIGKILL the referee"),
    "router": Fault("kill", "router", "SIGKILL the Zenoh router (restarted on its port)"),
    "sigstop": Fault("stop", "kinematics", "SIGSTOP kinematics for 3 s, then SIGCONT"),
    "lossy-camera": Fault("lossy", f"perception-{TEAM}", "1 camera frame in 5 dropped, the rest 100 ms late, 20 s"),
}

#: instance name on the bus of a stack service (the match's sim runs as `sim`)
BUS_NAME = {"sim-match": "sim"}


@dataclass
class FaultResult:
    """What one fault did: when (match s; epoch s from the injection to the end of the recovery),
``recovery_s`` (wall s to a successor's RUNNING status), ``degraded`` (who reported DEGRADED
meanwhile), the arm's maximum speed while the strategy was gone and whether it was held,
joint-limit violations, the gap in the recorded statuses, the match's score and ``survived``."""

    name: str
    injected_at_s: float = 0.0
    wall_from: float = 0.0  #: epoch s of the injection and of the end of the recovery
    wall_to: float = 0.0
    recovery_s: float | None = None
    rejoined: bool = False
    degraded: list[str] = field(default_factory=list)
    brake_max_speed: float | None = None
    brake_held: bool | None = None
    limit_violations: int = 0
    gap_s: float | None = None
    score: float | None = None
    score_undisturbed: float | None = None
    survived: bool = False
    note: str = ""

    def as_json(self) -> dict[str, Any]:
        r = {k: v for k, v in self.__dict__.items() if k not in ("name", "wall_from", "wall_to")}
        for k in ("recovery_s", "brake_max_speed", "gap_s"):
            if r[k] is not None:
                r[k] = round(float(r[k]), 3)
        return r


def _killpg(pid: int, sig: int) -> None:
    try:
        os.killpg(pid, sig)
    except ProcessLookupError:
        pass


def inject(name: str, match: MatchProcess, obs: Observer, timeout_s: float = 240.0) -> FaultResult:
    """Inject fault ``name`` now into ``match``; returns once the service is back (or the timeout)."""
    f = FAULTS[name]
    res = FaultResult(name, injected_at_s=round(obs.match_time(), 2))
    pids = match.pids()
    pid = pids.get(f.service)
    if pid is None:
        res.note = f"{f.service} not in the stack ({', '.join(sorted(pids))})"
        return res
    bus = BUS_NAME.get(f.service, f.service)
    v0 = obs.limit_violations
    t0 = time.monotonic()
    res.wall_from = time.time()
    if f.kind == "kill":
        if f.service.startswith("strategy-"):
            # the bridge notices the token gone and brakes (lease): judged from 1 bus s after the
            # kill until the successor's token appears
            obs.speed_window(True, until_alive=bus, after_bus_s=1.0)
        _killpg(pid, signal.SIGKILL)
        back = obs.wait_back(bus, pid, t0, timeout_s)
        if f.service.startswith("strategy-"):
            res.brake_max_speed = obs.window_max_speed()
            obs.speed_window(False)
            # no sample in the window: the successor was up within the second (nothing to judge)
            res.brake_held = res.brake_max_speed is None or res.brake_max_speed < 0.05
    elif f.kind == "stop":
        _killpg(pid, signal.SIGSTOP)
        time.sleep(3.0)
        _killpg(pid, signal.SIGCONT)
        t_cont = time.monotonic()
        b = obs.wait_back(bus, 0, t_cont, timeout_s)
        back = None if b is None else b + (t_cont - t0)
    else:  # lossy: a perception whose camera link loses frames for the next 600 of them
        ans = request(str(match.info["socket"]), {"op": "swap", "service": f.service,
                                                  "set": {"PICKBUS_FAULTS": "perception.lossy_camera:600"},
                                                  "timeout_s": 120}, timeout_s=180.0)
        back = float(ans.get("wall_s", 0.0)) if ans.get("ok") else None
        res.note = str(ans.get("message", ""))
        time.sleep(20.0)  # the window: about 20 s of frames
    res.recovery_s = back
    res.wall_to = time.time()
    res.rejoined = back is not None
    res.degraded = obs.degraded_between(t0, time.monotonic(), bus)
    res.limit_violations = obs.limit_violations - v0
    return res


# -- recordings -----------------------------------------------------------------------------------

def recorded_statuses(rec_dir: Path, cell: str, services: list[str]) -> tuple[
        bool, int, dict[str, list[tuple[int, int]]]]:
    """(every file readable, file count, per service the sorted ``(wall_ns, pid)`` of its
    ServiceStatus messages across the files: the statuses' ``header.wall_ns`` and ``pid``). A file
    cut by a SIGKILL is read as far as its last complete record
    (:func:`pickbus.mcap.recover.scan`, what ``pickbus mcap recover`` keeps)."""
    from mcap.records import Channel, Message

    from pickbus.mcap.recover import ScanReport, scan

    topics = {f"pickbus/{cell}/{s}/status": s for s in services}
    times: dict[str, list[tuple[int, int]]] = {s: [] for s in services}
    ok = True
    files = sorted(rec_dir.glob("*.mcap"))
    for p in files:
        chans: dict[int, str] = {}
        rep = ScanReport()
        try:
            with open(p, "rb") as fh:
                for rec in scan(fh, rep):
                    if isinstance(rec, Channel):
                        chans[rec.id] = rec.topic
                    elif isinstance(rec, Message) and chans.get(rec.channel_id) in topics:
                        m = common_pb2.ServiceStatus()
                        m.ParseFromString(rec.data)
                        times[topics[chans[rec.channel_id]]].append((m.header.wall_ns, m.pid))
        except (OSError, ValueError):
            ok = False
            continue
        if rep.messages == 0:
            ok = False
    for ts in times.values():
        ts.sort()
    return ok and bool(files), len(files), times


def gap_visible(ts: list[int], gap_s: float | None) -> bool:
    """Whether a gap (s) in a service's status times ``ts`` (ns) stands out from its normal period:
    more than 1.3 x its median interval (a status a wall second: a gap over 1.3 s is the missing
    service; a fast restart on a quiet machine leaves 1.5-2 s)."""
    if gap_s is None or len(ts) < 3:
        return False
    median = statistics.median(b - a for a, b in zip(ts, ts[1:])) * 1e-9
    return gap_s > 1.3 * median


def restarted_in(samples: list[tuple[int, int]], t0: float, t1: float, margin_s: float = 3.0) -> bool:
    """Whether a service's recorded statuses ``(wall_ns, pid)`` show a new process after the epoch
    s ``t0`` of a kill: a status from another pid than the last one before ``t0``, by ``t1`` +
    ``margin_s`` (its first status may follow its token). A restart faster than the status period
    leaves no gap in the times (:func:`gap_visible`) but always a new pid."""
    a, b = int(t0 * 1e9), int((t1 + margin_s) * 1e9)
    before = [pid for t, pid in samples if t < a]
    if not before:
        return False
    return any(pid != before[-1] for t, pid in samples if a <= t <= b)


def fault_visible(kind: str, samples: list[tuple[int, int]], t0: float, t1: float) -> tuple[bool, float | None]:
    """(whether the recording shows the fault of ``kind`` in a service's statuses, the gap s there):
    a kill shows as a gap (:func:`gap_visible`) or a new pid (:func:`restarted_in`); a stop as a gap."""
    ts = [t for t, _ in samples]
    gap = gap_in(ts, t0, t1)
    seen = gap_visible(ts, gap) or (kind == "kill" and restarted_in(samples, t0, t1))
    return seen, gap


def gap_in(ts: list[int], t0: float, t1: float) -> float | None:
    """The longest gap (s) between two wall times of ``ts`` (ns) that overlaps [t0, t1] (epoch s)."""
    a, b = int(t0 * 1e9), int(t1 * 1e9)
    gaps = [(y - x) * 1e-9 for x, y in zip(ts, ts[1:]) if y >= a and x <= b]
    return max(gaps) if gaps else None
