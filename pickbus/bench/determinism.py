"""``pickbus bench determinism [--seed S] [--runs N] [--burn K] [--teams T] --json``: the same match,
played ``--runs`` times under lockstep time (the last ``--burn`` of them with two CPU-burning
processes beside it), then as many times under ``--clock realtime --speed max --pace perception``
for the difference.

Per clock mode the JSON has ``runs``, ``scores`` (list), ``identical_scores`` (all equal to the
point), ``identical_events`` (the referee's event list: kinds, blocks and sim times), ``command_hash``
(the sim's digest of every arm and gripper command, in order, with the sim time it was taken at;
ids, leases and wall-clock fields left out: :mod:`bridge.sim.digest`; the first run's),
``identical_commands`` and ``wall_s`` (list). The lockstep keys are also at the top level.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from typing import Any

from pickbus.testing.burners import burners
from pickbus.testing.match_runner import run_match

__all__ = ["HELP", "add_arguments", "run", "measure"]

HELP = "Play one seed several times in lockstep (some beside CPU burners) and in realtime: are they the same match?"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--runs", type=int, default=5, help="matches per clock mode")
    parser.add_argument("--burn", type=int, default=2, help="of those, how many run beside two CPU burners")
    parser.add_argument("--strategy", default="predictive")
    parser.add_argument("--teams", default="blue", help="blue, or red,blue for a two-team match")
    parser.add_argument("--opponent-strategy", default="predictive")
    parser.add_argument("--duration", type=float, default=240.0, help="match length, sim s")
    parser.add_argument("--no-realtime", dest="realtime", action="store_false",
                        help="skip the realtime comparison")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last line")


def _events(r: dict[str, Any]) -> list[tuple[str, str, str, float]]:
    return [(e.get("team", ""), e.get("kind", ""), e.get("block", ""), float(e.get("t", 0.0))) for e in r.get("events", [])]


def _match(args: argparse.Namespace, clock: str, burn: bool) -> dict[str, Any]:
    argv = ["--seed", str(args.seed), "--strategy", args.strategy, "--duration", str(args.duration),
            "--clock", clock, "--teams", args.teams, "--opponent-strategy", args.opponent_strategy]
    t0 = time.monotonic()
    if burn:
        with burners():
            r = run_match(argv, env=dict(os.environ))
    else:
        r = run_match(argv, env=dict(os.environ))
    r["_wall"] = time.monotonic() - t0
    r["_burn"] = burn
    return r


def measure(args: argparse.Namespace, clock: str) -> dict[str, Any]:
    """``args.runs`` matches under ``clock``; the figures of the module doc."""
    results = []
    for i in range(args.runs):
        burn = i >= args.runs - args.burn
        r = _match(args, clock, burn)
        print(f"{clock} run {i + 1}/{args.runs}{' (2 CPU burners)' if burn else ''}: score {r.get('score')} "
              f"commands {r.get('commands')} hash {str(r.get('command_hash'))[:16]} wall {r['_wall']:.0f} s",
              flush=True)
        results.append(r)
    scores = [r.get("score") for r in results]
    events = [_events(r) for r in results]
    hashes = [r.get("command_hash") for r in results]
    return {"runs": len(results), "scores": scores, "identical_scores": len(set(map(str, scores))) == 1,
            "identical_events": all(e == events[0] for e in events), "command_hash": hashes[0] if hashes else None,
            "identical_commands": len(set(hashes)) == 1 and hashes[0] is not None,
            "command_hashes": hashes, "wall_s": [round(r["_wall"], 1) for r in results],
            "burned": [r["_burn"] for r in results], "errors": [r.get("error") for r in results if r.get("error")],
            "lockstep": [r.get("lockstep") for r in results]}


def run(args: argparse.Namespace) -> int:
    out: dict[str, Any] = {"seed": args.seed, "strategy": args.strategy, "teams": args.teams,
                           "duration_s": args.duration, "load_before": os.getloadavg()[0]}
    lock = measure(args, "lockstep")
    out.update({k: lock[k] for k in ("runs", "scores", "identical_scores", "identical_events", "command_hash",
                                     "identical_commands")})
    out["lockstep"] = lock
    if args.realtime:
        out["realtime"] = measure(args, "realtime")
    out["load_after"] = os.getloadavg()[0]
    print(json.dumps(out))
    return 0
