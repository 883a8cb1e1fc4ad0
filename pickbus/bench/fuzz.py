"""``pickbus bench fuzz [--inputs N] [--seed S] [--no-stress] [--json]``: property-based fuzzing of
every bus input of a real cell, both arms (:mod:`pickbus.testing.fuzz`: at least N inputs, default
10,000, in rounds that each end with a check of the cell), then the oversized and flooding
inputs (:mod:`pickbus.testing.fuzz_stress`: a million-point trajectory, a 100 MB payload, 10,000
commands in a second).

JSON keys: ``fuzz_inputs``, ``fuzz_examples``, ``fuzz_targets``, ``fuzz_crashes`` (services that died or lost their
token, plus caught exceptions), ``crashed``, ``rejects_by_target`` (row -> reject or refusal code ->
count), ``rejects_counted`` (service -> counter delta in its ServiceStatus), ``uncounted``,
``unanswered``, ``limit_violations``, ``bridge_peak_rss_mb`` (the sim's VmHWM at the end), ``stress``
(per input: answers, peak RSS before / after, alive), ``checkpoints`` (what each check during the
campaign found), ``fuzz_wall_s`` (the campaign alone), ``seed``, ``wall_s``, ``load`` (1-min load
average at the start and end).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

HELP = "Fuzz every bus input of a real cell (hypothesis), then oversized and flooding commands; JSON figures."

__all__ = ["HELP", "add_arguments", "run", "measure"]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--inputs", type=int, default=10_000,
                        help="inputs to send at least, shared equally by the targets (default %(default)s)")
    parser.add_argument("--seed", type=int, default=0, help="hypothesis seed (the run is deterministic for a seed)")
    parser.add_argument("--no-stress", dest="stress", action="store_false",
                        help="skip the million-point trajectory, the 100 MB payload and the flood")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def measure(inputs: int = 10_000, seed: int = 0, stress: bool = True) -> dict[str, Any]:
    """Start a fuzz cell, fuzz it, stress the bridge, stop it; the figures."""
    from pickbus.testing.fuzz import FuzzCell
    from pickbus.testing.fuzz_run import run_fuzz
    from pickbus.testing.fuzz_stress import flood, huge_trajectory, take_lease

    t0 = time.monotonic()
    load0 = os.getloadavg()[0]
    with FuzzCell() as cell:
        rep = run_fuzz(cell, inputs=inputs, seed=seed)
        stressed: dict[str, Any] = {}
        if stress:
            lease = take_lease(cell)
            for r in (huge_trajectory(cell, points=1_000_000, lease=lease, command_id=77_000_001),
                      huge_trajectory(cell, payload_mb=100.0, lease=lease, command_id=77_000_002),
                      flood(cell, n=10_000, within_s=1.0, lease=lease)):
                stressed[r.name] = {k: v for k, v in r.summary().items() if k != "name"}
        alive = cell.alive()
        rss = cell.peak_rss_mb("sim")
    dead = [n for n, up in alive.items() if not up]
    crashed = rep.crashed + [f"{n} died during the stress inputs" for n in dead
                             if not any(c.startswith(n) for c in rep.crashed)]
    return {
        "fuzz_inputs": rep.inputs, "fuzz_examples": rep.examples, "fuzz_targets": rep.targets,
        "fuzz_crashes": len(crashed), "crashed": crashed,
        "rejects_by_target": rep.rejects, "rejects_counted": rep.counted, "uncounted": rep.uncounted,
        "unanswered": rep.unanswered, "ok_on_non_finite": rep.ok_on_non_finite,
        "limit_violations": rep.limit_violations + [v for s in stressed.values() for v in s["violations"]],
        "joint_states_checked": rep.joint_states, "bridge_peak_rss_mb": round(rss, 1), "stress": stressed,
        "checkpoints": rep.checkpoints, "fuzz_wall_s": rep.wall_s,
        "seed": seed, "wall_s": round(time.monotonic() - t0, 1), "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }


def run(args: argparse.Namespace) -> int:
    try:
        import hypothesis  # noqa: F401  (a dev dependency)
    except ImportError:
        print("pickbus bench fuzz: error: needs hypothesis (pip install -c constraints.txt -e '.[dev]')")
        return 2
    out = measure(args.inputs, args.seed, args.stress)
    print(f"fuzz: {out['fuzz_inputs']} inputs ({out['fuzz_examples']} examples, {out['fuzz_targets']} targets, "
          f"{len(out['checkpoints'])} checks, {out['fuzz_wall_s']} s), {out['fuzz_crashes']} crashes, "
          f"{len(out['uncounted'])} uncounted rejects, {len(out['unanswered'])} unanswered, "
          f"{len(out['limit_violations'])} limit violations; bridge peak RSS {out['bridge_peak_rss_mb']} MB")
    for name, s in out["stress"].items():
        print(f"  {name}: {s['answers']} alive={s['alive']} RSS {s['rss_before_mb']} -> {s['rss_after_mb']} MB")
    for c in out["crashed"]:
        print(f"  crash: {c}")
    if args.json:
        print(json.dumps(out))
    return 0 if out["fuzz_crashes"] == 0 else 1
