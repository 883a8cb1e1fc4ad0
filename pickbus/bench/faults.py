"""``pickbus bench faults --json``: what a match survives, with figures.

Each fault is injected into a real ``pickbus match`` (every service its own process, the launcher's
restart policies) on a fixed seed, while an observer on the bus watches the arm's joint state, every
service's liveliness token and status, and the score:

==================  =====================================================================================
kill-<service>      SIGKILL the process group of perception-blue, kinematics, gripper, strategy-blue,
                    recorder or referee; the restart policy brings it back
router              SIGKILL the Zenoh router; the launcher restarts it on its port, every client reconnects
sigstop             SIGSTOP kinematics for 3 s, then SIGCONT
lossy-camera        perception swapped (``pickbus swap``) for one that drops 1 camera frame in 5 and
                    handles the others 100 ms late for 600 frames (20 s at 30 Hz; fault point
                    ``perception.lossy_camera``)
mesh-cut            a match across two meshed routers (``compose.two-host.yaml``), each router's link to
                    the other through a TCP relay; both links cut for 5 s (its own match, no recording)
==================  =====================================================================================

Per fault the checks are: the arm never leaves its joint limits; while the strategy is gone the
arm is braked and held (joint speeds below 0.05 rad/s from 1 s after the kill); a service that
needs the missing one reports DEGRADED meanwhile (``degraded``: who did); the service rejoins (a
new liveliness token and a RUNNING status from a new pid; ``recovery_s``: wall s from the fault to
that); the match ends with a final score; the recording (a folder, a new file per recorder start)
is readable and shows the fault in the service's status: a gap there (``gap_s``), or for a kill
a status from a new pid (a restart faster than the status period leaves no gap).

``--mode serial`` (default) injects the faults one after another into one match (each after the
previous one has recovered, ``--gap`` sim s apart): the score is then the match's, shared by the
faults; ``--mode separate`` plays one match per fault. ``score_undisturbed`` comes from one match
without faults on the same seed. ``swap``: a match that starts periodic and swaps to predictive at
``--swap-at`` s (``pickbus swap strategy-blue --set policy=predictive``), against a periodic-only
match. ``fuzz_inputs`` / ``fuzz_crashes`` come from :mod:`pickbus.testing.fuzz` when it provides
``fuzz_counts()`` (null otherwise). Wall figures depend on the machine's load (``load`` in the JSON).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.kin.panda import PandaModel
from pickbus.launch.control import launchers, request
from pickbus.v1 import common_pb2, match_pb2, robot_pb2

__all__ = ["HELP", "add_arguments", "run", "FAULTS", "Observer", "MatchProcess", "inject", "FaultResult",
           "recorded_statuses", "fault_visible"]

HELP = "Faults a match survives (SIGKILL each service, the router, SIGSTOP, a lossy camera) and a strategy swap."

CLI = [sys.executable, "-m", "pickbus.cli.main"]
TEAM = "blue"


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
_BUS_NAME = {"sim-match": "sim"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--strategy", default="predictive", help="policy of the faulted matches")
    parser.add_argument("--duration", type=float, default=240.0, help="match length, sim s")
    parser.add_argument("--faults", default=",".join(FAULTS), help=f"comma-separated, of: {', '.join(FAULTS)}")
    parser.add_argument("--mode", choices=("serial", "separate"), default="serial")
    parser.add_argument("--first-at", type=float, default=25.0, help="sim s of the first fault")
    parser.add_argument("--gap", type=float, default=12.0, help="sim s between faults (serial mode)")
    parser.add_argument("--swap-at", type=float, default=90.0, help="sim s of the periodic -> predictive swap")
    parser.add_argument("--skip", default="", help="comma-separated parts to skip: undisturbed, faults, mesh, swap")
    parser.add_argument("--workdir", default=None, help="folder for logs and recordings (default: a temp folder)")


# -- the match process and the observer ---------------------------------------------------------

class MatchProcess:
    """``pickbus match`` as a child process group; its launcher's description (cell, router, socket)."""

    def __init__(self, workdir: Path, name: str, seed: int, strategy: str, duration: float,
                 record: bool = True, env: dict[str, str] | None = None) -> None:
        self.dir = workdir / name
        self.dir.mkdir(parents=True, exist_ok=True)
        self.record_dir = self.dir / "rec"
        argv = [*CLI, "match", "--seed", str(seed), "--strategy", strategy, "--duration", str(duration),
                "--logs", str(self.dir / "logs"), "--json"]
        if record:
            argv += ["--record", str(self.record_dir) + "/"]
        self.err = open(self.dir / "match.err", "wb")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.err, stdin=subprocess.DEVNULL,
                                     env={**os.environ, **(env or {})}, start_new_session=True)
        self.info: dict[str, Any] = {}

    def launcher(self, timeout_s: float = 300.0) -> dict[str, Any]:
        """The launcher's description, once its control socket is up."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.proc.poll() is None:
            found = [i for i in launchers() if int(i.get("pid", 0)) == self.proc.pid]
            if found:
                self.info = found[0]
                return self.info
            time.sleep(0.5)
        raise RuntimeError(f"no launcher for the match (exit {self.proc.poll()}); see {self.dir}")

    def pids(self) -> dict[str, int]:
        ans = request(str(self.info["socket"]), {"op": "list"}, timeout_s=10.0)
        return {str(k): int(v) for k, v in (ans.get("services") or {}).items()}

    def result(self, timeout_s: float) -> dict[str, Any]:
        """Wait for the match to end; its JSON (``{"error": ...}`` if none)."""
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            out, _ = self.proc.communicate()
        finally:
            self.err.close()
        lines = [ln for ln in out.decode(errors="replace").splitlines() if ln.startswith("{")]
        try:
            res: dict[str, Any] = json.loads(lines[-1]) if lines else {"error": "no JSON"}
        except ValueError:
            res = {"error": "bad JSON"}
        res["rc"] = self.proc.returncode
        return res

    def kill(self) -> None:
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=60)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


@dataclass
class _Status:
    state: int
    pid: int
    wall: float


class Observer:
    """Watches one match on the bus: joint limits, arm speed, tokens, statuses, score (thread-safe)."""

    def __init__(self, cell: str, endpoint: str) -> None:
        self.node = Node(f"faultbench-{os.getpid()}", BusConfig(cell=cell, connect=(endpoint,)))
        m = PandaModel()
        self.lo, self.hi = list(m.lower), list(m.upper)
        self._lock = threading.Lock()
        self.limit_violations = 0
        self.max_speed_window: float | None = None  #: max joint speed while a window is open
        self._window = False
        self._window_until_alive = ""  #: the window closes when this service's token comes back
        self._window_from_ns = 0  #: joint states stamped before this (bus ns) do not count
        self._joint_ns = 0
        self._window_gone = False
        self.alive: dict[str, bool] = {}
        self.alive_changes: list[tuple[float, str, bool]] = []
        self.status: dict[str, _Status] = {}
        self.degraded: list[tuple[float, str]] = []
        self.score = self.node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=1)
        self.node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, self._on_joints, arm=TEAM, queue_size=1)
        self.node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, self._on_status, service="*",
                            queue_size=1)
        self._tok = self.node.watch_alive("*", self._on_alive)

    def _on_joints(self, m: robot_pb2.JointState) -> None:
        q = list(m.position)
        bad = any(not math.isfinite(v) or v < lo - 1e-3 or v > hi + 1e-3 for v, lo, hi in zip(q, self.lo, self.hi))
        sp = max((abs(v) for v in m.velocity), default=0.0)
        with self._lock:
            self._joint_ns = m.header.stamp_ns
            if bad:
                self.limit_violations += 1
            if self._window and m.header.stamp_ns >= self._window_from_ns:
                self.max_speed_window = max(self.max_speed_window or 0.0, sp)

    def _on_status(self, m: common_pb2.ServiceStatus) -> None:
        now = time.monotonic()
        with self._lock:
            self.status[m.service] = _Status(m.state, m.pid, now)
            if m.state == common_pb2.ServiceStatus.DEGRADED:
                self.degraded.append((now, m.service))

    def _on_alive(self, name: str, up: bool) -> None:
        with self._lock:
            self.alive[name] = up
            self.alive_changes.append((time.monotonic(), name, up))
            if name == self._window_until_alive:
                if not up:
                    self._window_gone = True
                elif self._window_gone:  # the successor's token: it may move the arm from now on
                    self._window = False

    def speed_window(self, on: bool, until_alive: str = "", after_bus_s: float = 0.0) -> None:
        """Open (``on``) or close the window of :attr:`max_speed_window`, counting joint states from
        ``after_bus_s`` bus s on (the time to brake); an open one closes by itself when
        ``until_alive``'s token appears (a successor that may move the arm)."""
        with self._lock:
            self._window_from_ns = self._joint_ns + int(after_bus_s * 1e9)
            self._window = on
            self._window_gone = False
            self._window_until_alive = until_alive if on else ""
            if on:
                self.max_speed_window = None

    def match_time(self) -> float:
        m = self.score.latest()
        return float(m.match_time_s) if m is not None else 0.0

    def wait_time(self, t_s: float, alive: Callable[[], bool]) -> bool:
        """Wait until the match time reaches ``t_s`` (False: the match ended first)."""
        while alive():
            if self.match_time() >= t_s:
                return True
            try:
                self.score.recv(timeout_s=1.0)
            except BusTimeout:
                pass
        return False

    def wait_back(self, name: str, old_pid: int, since: float, timeout_s: float) -> float | None:
        """Wall s from ``since`` until ``name`` is alive with a RUNNING status from a pid other than
        ``old_pid`` (0: any pid, a status newer than ``since``); None if not within ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            with self._lock:
                st = self.status.get(name)
                up = self.alive.get(name, False)
            if up and st is not None and st.state == common_pb2.ServiceStatus.RUNNING and st.wall > since \
                    and (old_pid == 0 or st.pid != old_pid):
                return st.wall - since
            time.sleep(0.1)
        return None

    def degraded_between(self, t0: float, t1: float, exclude: str) -> list[str]:
        with self._lock:
            return sorted({s for t, s in self.degraded if t0 <= t <= t1 and s != exclude})

    def close(self) -> None:
        self.node.close()


# -- faults ---------------------------------------------------------------------------------------

@dataclass
class FaultResult:
    """What one fault did (see the module doc)."""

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
    bus = _BUS_NAME.get(f.service, f.service)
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
            with obs._lock:
                res.brake_max_speed = obs.max_speed_window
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


# -- the bench ------------------------------------------------------------------------------------

def _score(res: dict[str, Any]) -> float | None:
    v = res.get("score")
    return float(v) if isinstance(v, (int, float)) else None


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return ""


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _play_with_faults(workdir: Path, tag: str, args: argparse.Namespace, names: list[str]) -> tuple[
        list[FaultResult], dict[str, Any]]:
    m = MatchProcess(workdir, tag, args.seed, args.strategy, args.duration)
    results: list[FaultResult] = []
    obs: Observer | None = None
    try:
        info = m.launcher()
        obs = Observer(str(info["cell"]), str(info["endpoint"]))
        t_next = args.first_at
        for n in names:
            if not obs.wait_time(t_next, lambda: m.proc.poll() is None):
                results.append(FaultResult(n, note="the match ended before the fault"))
                continue
            _progress(f"[{tag}] t={obs.match_time():.1f}s  inject {n}")
            r = inject(n, m, obs)
            _progress(f"[{tag}]   {n}: rejoined={r.rejoined} recovery_s={r.recovery_s} degraded={r.degraded} "
                      f"brake_held={r.brake_held}")
            results.append(r)
            t_next = obs.match_time() + args.gap
        res = m.result(timeout_s=300.0 + args.duration * 30.0)
        total_violations = obs.limit_violations
    finally:
        if obs is not None:
            obs.close()
        if m.proc.poll() is None:
            m.kill()
    cell = str(m.info.get("cell", f"match{args.seed}"))
    ok, nfiles, samples = recorded_statuses(m.record_dir, cell, sorted({_BUS_NAME.get(FAULTS[n].service,
                                                                                   FAULTS[n].service)
                                                                      for n in names}))
    res["recording"] = {"readable": ok, "files": nfiles}
    res["limit_violations"] = total_violations
    for r in results:
        r.score = _score(res)
        svc = _BUS_NAME.get(FAULTS[r.name].service, FAULTS[r.name].service)
        seen, r.gap_s = fault_visible(FAULTS[r.name].kind, samples.get(svc, []), r.wall_from, r.wall_to)
        gap_ok = (nfiles >= 2) if r.name == "kill-recorder" else seen
        if FAULTS[r.name].kind == "lossy":
            gap_ok = True  # perception is swapped without a gap (the new one is healthy first)
        r.survived = bool(r.rejoined and r.score is not None and ok and gap_ok and r.limit_violations == 0
                          and r.brake_held is not False and res.get("rc") == 0)
    return results, res


def run(args: argparse.Namespace) -> int:
    workdir = Path(args.workdir) if args.workdir else Path(tempfile.mkdtemp(prefix="pickbus-bench-faults-"))
    workdir.mkdir(parents=True, exist_ok=True)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    names = [n.strip() for n in args.faults.split(",") if n.strip()]
    unknown = [n for n in names if n not in FAULTS]
    if unknown:
        raise SystemExit(f"unknown fault(s) {', '.join(unknown)}; valid: {', '.join(FAULTS)}")
    t0 = time.monotonic()
    out: dict[str, Any] = {"seed": args.seed, "strategy": args.strategy, "duration_s": args.duration,
                           "mode": args.mode, "load_start": _load(), "workdir": str(workdir)}
    undisturbed: float | None = None
    if "undisturbed" not in skip:
        _progress("undisturbed match")
        u = MatchProcess(workdir, "undisturbed", args.seed, args.strategy, args.duration, record=False)
        ures = u.result(timeout_s=300.0 + args.duration * 30.0)
        undisturbed = _score(ures)
        out["undisturbed"] = {"score": undisturbed, "wall_time_s": ures.get("wall_time_s")}
    results: list[FaultResult] = []
    if "faults" not in skip:
        if args.mode == "serial":
            rs, mres = _play_with_faults(workdir, "faults", args, names)
            results += rs
            out["faulted_match"] = {k: mres.get(k) for k in ("score", "wall_time_s", "restarts", "recording", "rc",
                                                           "error", "limit_violations")}
        else:
            for n in names:
                rs, _ = _play_with_faults(workdir, f"fault-{n}", args, [n])
                results += rs
    for r in results:
        r.score_undisturbed = undisturbed
    out["faults_tried"] = len(results)
    out["faults_survived"] = sum(1 for r in results if r.survived)
    out["faults"] = {r.name: r.as_json() for r in results}
    if "mesh" not in skip:
        _progress("mesh-cut match: two meshed routers, both links cut for 5 s")
        m = mesh_cut(workdir, args)
        m.score_undisturbed = undisturbed
        results.append(m)
        out["faults"]["mesh-cut"] = m.as_json()
        out["faults_tried"] = len(results)
        out["faults_survived"] = sum(1 for r in results if r.survived)
    out.update(_fuzz(args.seed))
    if "swap" not in skip:
        out["swap"] = _swap(workdir, args)
    out["load_end"] = _load()
    out["wall_s"] = round(time.monotonic() - t0, 1)
    print(json.dumps(out))
    return 0


def _fuzz(seed: int = 0) -> dict[str, Any]:
    """``fuzz_inputs`` / ``fuzz_crashes`` from the fuzz suite's counts (null when it has none): a
    fresh fuzz cell (both arms) sent 10,000 inputs on ``seed`` (``fuzz_wall_s``, ``fuzz_load``: the
    1-min load average at its start and end)."""
    t0, load0 = time.monotonic(), _load()
    try:
        mod = importlib.import_module("pickbus.testing.fuzz")
        fn = getattr(mod, "fuzz_counts", None)
        if fn is None:
            return {"fuzz_inputs": None, "fuzz_crashes": None, "fuzz_note": "pickbus.testing.fuzz has no fuzz_counts()"}
        _progress("fuzz: 10,000 inputs on a fresh cell")
        c = fn(inputs=10_000, seed=seed)
        return {"fuzz_inputs": c.get("inputs"), "fuzz_crashes": c.get("crashes"),
                "fuzz_wall_s": round(time.monotonic() - t0, 1), "fuzz_load": [load0, _load()], "fuzz": c}
    except Exception as exc:  # the fuzz suite's failure is a figure, not this bench's crash
        return {"fuzz_inputs": None, "fuzz_crashes": None, "fuzz_note": f"fuzz counts failed: {exc!r}"}


def _swap(workdir: Path, args: argparse.Namespace) -> dict[str, Any]:
    """Periodic, swapped to predictive at ``args.swap_at``; and periodic only, same seed."""
    _progress("swap match: periodic, predictive from t=%.0f s" % args.swap_at)
    m = MatchProcess(workdir, "swap", args.seed, "periodic", args.duration, record=False)
    swap_ans: dict[str, Any] = {}
    obs: Observer | None = None
    try:
        info = m.launcher()
        obs = Observer(str(info["cell"]), str(info["endpoint"]))
        if obs.wait_time(args.swap_at, lambda: m.proc.poll() is None):
            t = obs.match_time()
            p = subprocess.run([*CLI, "swap", "strategy-blue", "--set", "policy=predictive",
                                "--launcher", str(m.proc.pid)], capture_output=True, text=True, timeout=300)
            lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
            swap_ans = json.loads(lines[-1]) if lines else {"ok": False, "message": p.stderr.strip()}
            swap_ans["at_s"] = round(t, 1)
        res = m.result(timeout_s=300.0 + args.duration * 30.0)
    finally:
        if obs is not None:
            obs.close()
        if m.proc.poll() is None:
            m.kill()
    _progress("periodic-only match")
    p_only = MatchProcess(workdir, "periodic-only", args.seed, "periodic", args.duration, record=False)
    pres = p_only.result(timeout_s=300.0 + args.duration * 30.0)
    return {"score": _score(res), "score_periodic_only": _score(pres), "swapped": swap_ans,
            "wall_time_s": res.get("wall_time_s"), "periodic_only_wall_time_s": pres.get("wall_time_s")}


# -- the link between two meshed routers ------------------------------------------------------------

class LinkProxy:
    """A TCP relay from ``listen`` (127.0.0.1:port) to ``target``: one router's link to its peer.
    :meth:`cut` closes every relayed connection and refuses new ones for a while (a cable pulled)."""

    def __init__(self, target_port: int) -> None:
        import socket as _s

        self._socket = _s
        self.target = ("127.0.0.1", target_port)
        self.port = free_port()
        self._lock = threading.Lock()
        self._conns: list[Any] = []
        self._cut_until = 0.0
        self._stop = threading.Event()
        self._srv = _s.create_server(("127.0.0.1", self.port))
        self._srv.settimeout(0.2)
        threading.Thread(target=self._accept, name="link-proxy", daemon=True).start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                c, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            if time.monotonic() < self._cut_until:
                c.close()
                continue
            try:
                u = self._socket.create_connection(self.target, timeout=2.0)
            except OSError:
                c.close()
                continue
            u.settimeout(None)
            with self._lock:
                self._conns += [c, u]
            for a, b in ((c, u), (u, c)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, a: Any, b: Any) -> None:
        try:
            while True:
                data = a.recv(65536)
                if not data:
                    break
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.close()
            except OSError:
                pass

    def cut(self, seconds: float) -> None:
        """Drop the link now and refuse it for ``seconds`` wall s."""
        self._cut_until = time.monotonic() + seconds
        with self._lock:
            conns, self._conns = self._conns, []
        for s in conns:
            try:
                s.shutdown(self._socket.SHUT_RDWR)
                s.close()
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self.cut(0.0)
        self._srv.close()


#: the two-host deployment: ./compose.two-host.yaml, else the installed package's copy (find_compose)
TWO_HOST = "compose.two-host.yaml"
_ROBOT_SIDE = ["router", "sim", "gripper"]
_COMPUTE_SIDE = ["router", "kinematics", f"perception-{TEAM}", f"strategy-{TEAM}", "referee"]


def mesh_cut(workdir: Path, args: argparse.Namespace, cut_s: float = 5.0) -> FaultResult:
    """A match across two meshed routers (``compose.two-host.yaml``: robot host A with the sim and the
    gripper, compute host B with the rest), each router's link to the other through a
    :class:`LinkProxy`; at ``--first-at`` both links are cut for ``cut_s`` s. Recovery: from the cut
    to every compute service seen alive again from A."""
    from pickbus.launch import Stack, find_compose, load_graph

    two_host = find_compose(TWO_HOST)
    res = FaultResult("mesh-cut")
    port_a, port_b = free_port(), free_port()
    a, b = f"tcp/127.0.0.1:{port_a}", f"tcp/127.0.0.1:{port_b}"
    to_b, to_a = LinkProxy(port_b), LinkProxy(port_a)
    logs = workdir / "mesh-cut"
    cell = f"mesh{args.seed}"
    stacks = []
    obs_a: Observer | None = None
    obs_b: Observer | None = None
    try:
        for role, own, peer, names in (("robot", a, to_b.endpoint, _ROBOT_SIDE),
                                       ("compute", b, to_a.endpoint, _COMPUTE_SIDE)):
            graph = load_graph(two_host, {**os.environ, "PICKBUS_HOST": role, "PICKBUS_PEER": peer})
            st = Stack(own, logs / role, graph, supervise=True, restart={"sim": "no"})
            env = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": TEAM, "PICKBUS_DURATION": str(args.duration),
                       "PICKBUS_SEED": str(args.seed), "PICKBUS_POLICY": args.strategy,
                       "PICKBUS_SIM_DURATION": str(args.duration + 3.0), "PICKBUS_SPEED": "max",
                       "PICKBUS_EXIT_ON_FINAL": "0"} for n in names}
            st.start(names, env)
            stacks.append(st)
        obs_a, obs_b = Observer(cell, a), Observer(cell, b)
        compute = {"kinematics", f"perception-{TEAM}", f"strategy-{TEAM}", "referee", "router-compute"}
        if not obs_b.wait_time(args.first_at, lambda: True if stacks[0].find("sim") is None else
                               stacks[0].find("sim").popen.poll() is None):  # type: ignore[union-attr]
            res.note = "the match ended before the cut"
            return res
        res.injected_at_s = round(obs_b.match_time(), 2)
        res.wall_from = time.time()
        v0 = obs_a.limit_violations
        obs_a.speed_window(True, until_alive=f"strategy-{TEAM}", after_bus_s=1.0)
        t0 = time.monotonic()
        to_b.cut(cut_s)
        to_a.cut(cut_s)
        back = None
        end = t0 + 120.0
        while time.monotonic() < end:
            with obs_a._lock:
                up = all(obs_a.alive.get(n, False) for n in compute)
            if up and time.monotonic() > t0 + cut_s:
                back = time.monotonic() - t0
                break
            time.sleep(0.1)
        res.wall_to = time.time()
        with obs_a._lock:
            res.brake_max_speed = obs_a.max_speed_window
        obs_a.speed_window(False)
        res.brake_held = res.brake_max_speed is None or res.brake_max_speed < 0.05
        res.recovery_s, res.rejoined = back, back is not None
        res.degraded = sorted(set(obs_a.degraded_between(t0, time.monotonic(), "")) |
                              set(obs_b.degraded_between(t0, time.monotonic(), "")))
        final = None
        end = time.monotonic() + 300.0 + args.duration * 30.0
        while final is None and time.monotonic() < end:
            try:
                s = obs_b.score.recv(timeout_s=5.0)
            except BusTimeout:
                continue
            final = s if s.final else None
        res.limit_violations = obs_a.limit_violations - v0
        if final is not None:
            res.score = round(sum(t.score for t in final.teams if t.team == TEAM), 1)
        alive_all = all(all(st.alive().values()) for st in stacks)
        res.survived = bool(res.rejoined and final is not None and res.limit_violations == 0 and res.brake_held
                            and alive_all)
        res.note = f"no recording in this layout; services all up at the end: {alive_all}"
        return res
    finally:
        for o in (obs_a, obs_b):
            if o is not None:
                o.close()
        for st in reversed(stacks):
            st.stop()
        to_b.close()
        to_a.close()
