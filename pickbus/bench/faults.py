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
mesh-cut            a match across two meshed routers (``compose.two-host.yaml``), their link through
                    Toxiproxy; cut for 5 s, both proxies disabled (its own match, no recording)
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

The rigs it stands on, shared with the fault-tolerance tests: the fault registry and
:func:`~pickbus.testing.fault_injection.inject` (:mod:`pickbus.testing.fault_injection`), the
:class:`~pickbus.testing.observer.Observer`, the match process
(:class:`~pickbus.testing.match_runner.MatchProcess`) and the routers' link
(Toxiproxy: :class:`~pickbus.testing.link.RouterLink`); this module is the scenarios and the report.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pickbus.bus.config import free_port
from pickbus.errors import BusTimeout
from pickbus.testing.fault_injection import BUS_NAME, FAULTS, FaultResult, fault_visible, inject, recorded_statuses
from pickbus.testing.link import RouterLink
from pickbus.testing.toxiproxy import ToxiproxyError, ToxiproxyServer
from pickbus.testing.match_runner import MatchProcess, MatchRunner
from pickbus.testing.observer import TEAM, Observer

__all__ = ["HELP", "add_arguments", "run", "mesh_cut"]

HELP = "Faults a match survives (SIGKILL each service, the router, SIGSTOP, a lossy camera) and a strategy swap."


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
            if not obs.wait_time(t_next, m.alive):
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
    ok, nfiles, samples = recorded_statuses(m.record_dir, cell, sorted({BUS_NAME.get(FAULTS[n].service,
                                                                                   FAULTS[n].service)
                                                                      for n in names}))
    res["recording"] = {"readable": ok, "files": nfiles}
    res["limit_violations"] = total_violations
    for r in results:
        r.score = _score(res)
        svc = BUS_NAME.get(FAULTS[r.name].service, FAULTS[r.name].service)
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
        mod = importlib.import_module("pickbus.testing.fuzz_run")
        fn = getattr(mod, "fuzz_counts", None)
        if fn is None:
            return {"fuzz_inputs": None, "fuzz_crashes": None, "fuzz_note": "pickbus.testing.fuzz_run has no fuzz_counts()"}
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
        if obs.wait_time(args.swap_at, m.alive):
            t = obs.match_time()
            p = MatchRunner(timeout_s=300.0).run(["swap", "strategy-blue", "--set", "policy=predictive",
                                                  "--launcher", str(m.proc.pid)])
            swap_ans = p.result or {"ok": False, "message": p.stderr.strip()}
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


# -- the mesh cut: two meshed routers, the link between them cut -------------------------------------

#: the two-host deployment: ./compose.two-host.yaml, else the installed package's copy (find_compose)
TWO_HOST = "compose.two-host.yaml"
_ROBOT_SIDE = ["router", "sim", "gripper"]
_COMPUTE_SIDE = ["router", "kinematics", f"perception-{TEAM}", f"strategy-{TEAM}", "referee"]


def mesh_cut(workdir: Path, args: argparse.Namespace, cut_s: float = 5.0) -> FaultResult:
    """A match across two meshed routers (``compose.two-host.yaml``: robot host A with the sim and the
    gripper, compute host B with the rest), each router's link to the other through a
    Toxiproxy :class:`~pickbus.testing.link.RouterLink`; at ``--first-at`` the link is cut (both
    proxies disabled) for ``cut_s`` s. Recovery: from the cut to every compute service seen alive
    again from A."""
    from pickbus.launch import Stack, find_compose, load_graph

    two_host = find_compose(TWO_HOST)
    res = FaultResult("mesh-cut")
    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    try:
        server = ToxiproxyServer()
    except ToxiproxyError as exc:
        res.note = f"{exc}"
        return res
    logs = workdir / "mesh-cut"
    cell = f"mesh{args.seed}"
    stacks = []
    obs_a: Observer | None = None
    obs_b: Observer | None = None
    try:
        link = RouterLink(server, robot=a, compute=b)   # inside: the server is stopped if its proxies fail
        for role, own, peer, names in (("robot", a, link.robot_peer, _ROBOT_SIDE),
                                       ("compute", b, link.compute_peer, _COMPUTE_SIDE)):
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
        link.cut("disable")
        back = None
        end = t0 + 120.0
        while time.monotonic() < end:
            if link.cut_mode is not None and time.monotonic() >= t0 + cut_s:
                link.restore()
            if obs_a.all_alive(compute) and link.cut_mode is None:
                back = time.monotonic() - t0
                break
            time.sleep(0.1)
        res.wall_to = time.time()
        res.brake_max_speed = obs_a.window_max_speed()
        obs_a.speed_window(False)
        res.brake_held = res.brake_max_speed is None or res.brake_max_speed < 0.05
        res.recovery_s, res.rejoined = back, back is not None
        res.degraded = sorted(set(obs_a.degraded_between(t0, time.monotonic(), "")) |
                              set(obs_b.degraded_between(t0, time.monotonic(), "")))
        final = None
        end = time.monotonic() + 300.0 + args.duration * 30.0
        sim_done: float | None = None
        while final is None and time.monotonic() < end:
            if sim_done is None and stacks[0].finished("sim"):
                sim_done = time.monotonic()
            if sim_done is not None and time.monotonic() > sim_done + 30.0:
                res.note = "the sim ended and no final score reached the compute host within 30 s"
                break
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
        res.note = res.note or f"no recording in this layout; services all up at the end: {alive_all}"
        return res
    finally:
        for o in (obs_a, obs_b):
            if o is not None:
                o.close()
        for st in reversed(stacks):
            st.stop()
        server.stop()
