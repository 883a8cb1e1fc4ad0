"""``pickbus bench speed [--seed S] [--duration D] --json``: where a match's wall time goes.

Plays one match under lockstep time and the same seed under ``--clock realtime --speed max --pace
perception`` in the same run. Keys: ``wall_s`` and ``real_time_factor`` (sim s per wall s) of the
lockstep match, ``realtime_wall_s`` and ``realtime_real_time_factor``, ``ratio_vs_realtime``
(realtime wall / lockstep wall), ``cpu_s`` per service (each service's ``stopped`` log line:
``time.process_time()``), and ``sim``: inside the sim loop, wall seconds in physics, arm-camera
rendering (and frames rendered), the lockstep barrier, and the rest (publishing, the arms' control),
with ``physics_parts`` (MuJoCo's own stage timers: collision, making the constraints, the solver,
the whole step, and the mean contacts a step); ``lockstep``: the barrier's releases, why each was
due (``why``) and the wall seconds it held per reason (``why_s``).
``--profile DIR`` runs the lockstep match's services under cProfile (``profile``: the top functions
by own time per service; profiling slows them, so its wall figures are not the match's).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path
from typing import Any

from pickbus.cli.main import PROFILE_ENV
from pickbus.testing.match_runner import run_match

__all__ = ["HELP", "add_arguments", "run", "service_cpu"]

HELP = "One match in lockstep and in realtime: wall time, real-time factor, CPU per service, sim loop parts."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--strategy", default="predictive")
    parser.add_argument("--duration", type=float, default=240.0, help="match length, sim s")
    parser.add_argument("--no-realtime", dest="realtime", action="store_false", help="skip the realtime match")
    parser.add_argument("--profile", default=None, metavar="DIR",
                        help="run every service of the lockstep match under cProfile (PICKBUS_PROFILE_DIR): "
                             "<verb>-<pid>.prof files in DIR, and the top functions by own time per service in "
                             "the JSON (key profile)")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def top_functions(prof_dir: Path, n: int = 12) -> dict[str, list[str]]:
    """Per profile file (``<verb>-<pid>``), the ``n`` functions with the most own time:
    ``"own_s cum_s calls file:line(name)"``."""
    import pstats

    out: dict[str, list[str]] = {}
    for f in sorted(prof_dir.glob("*.prof")):
        st = pstats.Stats(str(f))
        rows = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:n]  # type: ignore[attr-defined]
        out[f.stem] = [f"{tt:.2f} {ct:.2f} {nc} {Path(fn).name}:{ln}({name})"
                       for (fn, ln, name), (_cc, nc, tt, ct, _callers) in rows]
    return out


def service_cpu(logs: Path) -> tuple[dict[str, float], dict[str, float]]:
    """(CPU s per service, the sim loop's parts) from the services' JSON logs in ``logs``."""
    cpu: dict[str, float] = {}
    sim: dict[str, float] = {}
    for f in sorted(logs.glob("*.log")):
        for line in f.read_text(errors="replace").splitlines():
            if '"cpu_s"' not in line:
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            cpu[f.stem] = float(rec.get("cpu_s", 0.0))
            if rec.get("msg") == "sim stopped":
                sim = {k: rec[k] for k in ("physics_s", "render_s", "barrier_s", "loop_s", "frames", "wall", "steps",
                                                       "physics_parts")
                       if k in rec}
                if "loop_s" in sim:
                    sim["other_s"] = round(float(sim["loop_s"]) - sum(float(sim.get(k, 0.0)) for k in
                                                                       ("physics_s", "render_s", "barrier_s")), 2)
    return cpu, sim


def _one(args: argparse.Namespace, clock: str, profile: str | None = None) -> dict[str, Any]:
    logs = Path(tempfile.mkdtemp(prefix=f"pickbus-speed-{clock}-"))
    env = dict(os.environ)
    if profile:
        env[PROFILE_ENV] = str(Path(profile).resolve())
    r = run_match(["--seed", str(args.seed), "--strategy", args.strategy, "--duration", str(args.duration),
                   "--clock", clock, "--logs", str(logs)], env=env)
    cpu, sim = service_cpu(logs)
    wall = float(r.get("wall_time_s") or 0.0)
    return {"wall_s": wall, "real_time_factor": round(args.duration / wall, 3) if wall else None,
            "score": r.get("score"), "cpu_s": cpu, "sim": sim, "lockstep": r.get("lockstep"), "logs": str(logs)}


def run(args: argparse.Namespace) -> int:
    out: dict[str, Any] = {"seed": args.seed, "strategy": args.strategy, "duration_s": args.duration,
                           "load_before": os.getloadavg()[0]}
    lock = _one(args, "lockstep", args.profile)
    if args.profile:
        out["profile"] = top_functions(Path(args.profile))
    print(f"lockstep: {lock['wall_s']} s wall, RTF {lock['real_time_factor']}, score {lock['score']}", flush=True)
    out.update({k: lock[k] for k in ("wall_s", "real_time_factor", "cpu_s", "sim", "score", "lockstep")})
    if args.realtime:
        rt = _one(args, "realtime")
        print(f"realtime: {rt['wall_s']} s wall, RTF {rt['real_time_factor']}, score {rt['score']}", flush=True)
        out.update({"realtime_wall_s": rt["wall_s"], "realtime_real_time_factor": rt["real_time_factor"],
                    "realtime_score": rt["score"], "realtime_cpu_s": rt["cpu_s"], "realtime_sim": rt["sim"],
                    "ratio_vs_realtime": round(rt["wall_s"] / lock["wall_s"], 3) if lock["wall_s"] else None})
    out["load_after"] = os.getloadavg()[0]
    print(json.dumps(out))
    return 0
