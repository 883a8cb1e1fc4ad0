"""``pickbus bench match``: the strategies over seeds, each seed one full ``pickbus match`` run.

For every strategy in ``--strategies`` and every seed in ``--seeds`` (ranges like ``1-10,12``):
one match (``--duration`` sim s, blue alone); with ``--perturb`` the same again with the hidden
calibration perturbation; with ``--two-team-seeds`` red (``--two-team-red``, default periodic) vs blue
predictive on one bus.
With ``--realism typical[,harsh]`` every strategy/seed also runs with the sim's realism at each
level (perturbed too when ``--perturb``); ``realism.off`` is the comparable set without realism
from the same run (the perturbed set with ``--perturb``, else the plain one); ``--realism-only``
skips the sets that comparison does not need.
Per run it reads the match's JSON result and the strategy's final ``strategy summary`` log record
(failed grasps, time to the 4th static block), and saves both as ``<logs>/<run>.result.json``;
``--resume --logs DIR`` reuses those, so an interrupted bench continues where it stopped.

Human lines go to stdout as runs finish; with ``--json`` the LAST stdout line is one object::

    {"strategies": {"<name>": {"score_median", "score_min", "score_max", "static_stacked_median",
                               "dynamic_stacked_median", "failed_grasps", "toppled_runs",
                               "t_fourth_static_median_s", "static4_within_90s", "runs": [...]}},
     "perturbed": {"<name>": {... same ..., "ratio_to_unperturbed"}},
     "two_team": {"runs": [...], "blue_score_median", "red_score_median", "sum_median"},
     "realism": {"<level>": {"<name>": {"score_median", "score_min", "dynamic_stacked_median", "toppled_runs",
                                        "excluded": [[...blocks the referee excluded...] per run],
                                        "ratio_to_off", ...}}},
     "targets": {...}, "config": {...}, "wall_time_s": ...}
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from services.strategy.policies import POLICIES
from pickbus.testing.match_runner import MatchRunner, NoJsonResult
from pickbus.testing.match_stats import aggregate, median, parse_seeds, read_summary, t_fourth_static

__all__ = ["HELP", "add_arguments", "run"]

HELP = "Benchmark the match strategies over seeds (full pickbus match runs); --json: one JSON object last."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", default="1-10", help="seeds, e.g. 1-10 or 1,4,7 (default %(default)s)")
    parser.add_argument("--strategies", default=",".join(POLICIES),
                        help=f"comma-separated, of {', '.join(POLICIES)} (default: all)")
    parser.add_argument("--perturb", action="store_true", help="also run every strategy/seed perturbed")
    parser.add_argument("--perturb-strategies", default=None,
                        help="strategies for the perturbed set (default: --strategies)")
    parser.add_argument("--realism", default="",
                        help="also run every strategy/seed with the sim's realism at these levels (typical, harsh; "
                             "comma-separated), perturbed when --perturb; compared with the same set without")
    parser.add_argument("--realism-only", action="store_true",
                        help="with --realism --perturb: skip the unperturbed set (only what the comparison needs)")
    parser.add_argument("--two-team-seeds", "--two-team", dest="two_team_seeds", default="",
                        help="seeds for red (--two-team-red) vs blue predictive on one bus (e.g. 1-3; default none)")
    parser.add_argument("--two-team-red", default="periodic", choices=POLICIES,
                        help="red's policy in the two-team matches (default %(default)s)")
    parser.add_argument("--duration", type=float, default=float(os.environ.get("PICKBUS_DURATION", "240")),
                        help="match length, sim s (default 240; env PICKBUS_DURATION)")
    parser.add_argument("--speed", default="max")
    parser.add_argument("--logs", default=None, help="keep every run's service logs under this folder")
    parser.add_argument("--resume", action="store_true",
                        help="reuse the results already saved under --logs (<run>.result.json) instead of replaying")
    parser.add_argument("--match-timeout", type=float, default=1800.0,
                        help="wall s per match before it is killed (a realism match on a loaded 2-core machine took 20+ min)")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last stdout line")


def _match(seed: int, strategy: str, args: argparse.Namespace, perturb: bool, two_team: bool,
           logs_root: Path, realism: str = "off") -> dict[str, Any]:
    red = getattr(args, "two_team_red", "periodic")
    tt = "2team" if red == "periodic" else f"2team-red{red}"
    real = "" if realism == "off" else f"-realism-{realism}"
    tag = f"{tt if two_team else strategy}{'-perturb' if perturb else ''}{real}-seed{seed}"
    logs = logs_root / tag
    saved = logs_root / f"{tag}.result.json"
    if args.resume and saved.exists():
        try:
            kept: dict[str, Any] = json.loads(saved.read_text())
            if "score" in kept:
                kept["resumed"] = True
                return kept
        except (OSError, json.JSONDecodeError):
            pass
    cmd = ["--seed", str(seed), "--team", "blue", "--strategy", strategy, "--duration", str(args.duration),
           "--speed", args.speed, "--logs", str(logs)]
    if perturb:
        cmd.append("--perturb")
    if realism != "off":
        cmd += ["--realism", realism]
    if two_team:
        cmd += ["--teams", "red,blue", "--opponent-strategy", red]
    t0 = time.monotonic()
    try:
        res = MatchRunner(timeout_s=args.match_timeout).match(cmd, margin_s=30.0)
    except NoJsonResult as exc:   # a failed run is a row of the report, not the bench's end
        res = {"error": str(exc)[-500:]}
    res.pop("_stderr", None)
    res.pop("_rc", None)
    res.setdefault("seed", seed)
    res.setdefault("strategy", strategy)
    res["bench_wall_s"] = round(time.monotonic() - t0, 1)
    res["perturbed"] = perturb
    res["realism"] = realism
    for team in (("red", "blue") if two_team else ("blue",)):
        s = read_summary(logs / f"strategy-{team}.log")
        res.setdefault("strategy_summary", {})[team] = {
            k: s.get(k) for k in ("policy", "static_placed", "dynamic_placed", "grasp_failures", "grasp_retries",
                                  "t_fourth_static_s", "place_failures", "recoveries", "calibration")}
    try:
        saved.write_text(json.dumps(res))
    except OSError:
        pass
    return res


def _line(kind: str, r: dict[str, Any]) -> str:
    if "score" not in r:
        return f"  {kind:<22} seed {r.get('seed')}: FAILED ({r.get('error', 'no result')}) wall {r['bench_wall_s']} s"
    s = r.get("strategy_summary", {}).get("blue", {})
    t4 = t_fourth_static(r)
    extra = ""
    if "teams" in r and "red" in r["teams"]:
        extra = f"  red={r['teams']['red']['score']:.0f}"
    return (f"  {kind:<22} seed {r['seed']:>3}: score {r['score']:>8.0f}  {r['static_stacked']}s+{r['dynamic_stacked']}d"
            f"  toppled {r.get('toppled', 0)}  failed grasps {s.get('grasp_failures')}  4th static "
            f"{'never' if t4 == float('inf') else f'{t4:.1f} s'}{extra}  wall {r['bench_wall_s']} s")


def run(args: argparse.Namespace) -> int:
    try:
        seeds = parse_seeds(args.seeds)
        tt_seeds = parse_seeds(args.two_team_seeds) if args.two_team_seeds else []
    except ValueError as exc:
        raise SystemExit(f"bad --seeds: {exc}") from None
    strategies = [s.strip() for s in args.strategies.split(",") if s.strip()]
    pstrategies = [s.strip() for s in (args.perturb_strategies or args.strategies).split(",") if s.strip()]
    bad = [s for s in strategies + pstrategies if s not in POLICIES]
    if bad:
        raise SystemExit(f"unknown strategy {bad}; valid: {', '.join(POLICIES)}")
    if args.resume and not args.logs:
        raise SystemExit("--resume needs --logs DIR (where the earlier runs saved their results)")
    logs_root = Path(args.logs) if args.logs else Path(tempfile.mkdtemp(prefix="pickbus-bench-match-"))
    logs_root.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    print(f"bench match: strategies {strategies}, seeds {seeds}, duration {args.duration} s"
          f"{', perturbed too' if args.perturb else ''}{f', two-team seeds {tt_seeds}' if tt_seeds else ''}; "
          f"logs {logs_root}", flush=True)
    levels = [x.strip() for x in args.realism.split(",") if x.strip() and x.strip() != "off"]
    if any(x not in ("typical", "harsh") for x in levels):
        raise SystemExit(f"bad --realism {args.realism!r}; valid: typical, harsh")
    out: dict[str, Any] = {"strategies": {}, "perturbed": {}, "two_team": {}, "realism": {}}
    skip_plain = bool(levels and args.realism_only and args.perturb)
    for strat in ([] if skip_plain else strategies):
        runs = []
        for seed in seeds:
            r = _match(seed, strat, args, False, False, logs_root)
            print(_line(strat, r), flush=True)
            runs.append(r)
        agg = aggregate(runs, args.duration)
        agg["runs"] = [_compact(r) for r in runs]
        out["strategies"][strat] = agg
        print(f"{strat}: median {agg['score_median']}  min {agg['score_min']}  max {agg['score_max']}  "
              f"static med {agg['static_stacked_median']}  dynamic med {agg['dynamic_stacked_median']}", flush=True)
    if args.perturb:
        for strat in pstrategies:
            runs = []
            for seed in seeds:
                r = _match(seed, strat, args, True, False, logs_root)
                print(_line(strat + " perturbed", r), flush=True)
                runs.append(r)
            agg = aggregate(runs, args.duration)
            agg["runs"] = [_compact(r) for r in runs]
            base = out["strategies"].get(strat, {}).get("score_median")
            agg["ratio_to_unperturbed"] = (round(agg["score_median"] / base, 3)
                                           if base and agg["score_median"] is not None else None)
            out["perturbed"][strat] = agg
            print(f"{strat} perturbed: median {agg['score_median']}  ratio {agg['ratio_to_unperturbed']}", flush=True)
    for level in levels:
        base_set = out["perturbed"] if args.perturb else out["strategies"]
        out["realism"].setdefault("off", {})
        for strat in strategies:
            runs = []
            for seed in seeds:
                r = _match(seed, strat, args, args.perturb, False, logs_root, realism=level)
                print(_line(f"{strat} {level}", r), flush=True)
                runs.append(r)
            agg = aggregate(runs, args.duration)
            agg["runs"] = [_compact(r) for r in runs]
            off = base_set.get(strat, {})
            out["realism"]["off"][strat] = {k: off.get(k) for k in ("score_median", "score_min", "dynamic_stacked_median",
                                                                     "toppled_runs", "excluded", "scores")}
            agg["ratio_to_off"] = (round(agg["score_median"] / off["score_median"], 3)
                                   if off.get("score_median") and agg["score_median"] is not None else None)
            agg["perturbed"] = bool(args.perturb)
            out["realism"].setdefault(level, {})[strat] = agg
            print(f"{strat} realism {level}: median {agg['score_median']}  min {agg['score_min']}  "
                  f"ratio to off {agg['ratio_to_off']}  toppled runs {agg['toppled_runs']}", flush=True)
    if tt_seeds:
        runs = []
        for seed in tt_seeds:
            r = _match(seed, "predictive", args, False, True, logs_root)
            print(_line("two-team (blue pred.)", r), flush=True)
            runs.append(r)
        ok = [r for r in runs if "teams" in r]
        out["two_team"] = {
            "runs": [_compact(r) for r in runs],
            "blue_score_median": median([float(r["teams"]["blue"]["score"]) for r in ok if "blue" in r["teams"]]),
            "red_score_median": median([float(r["teams"]["red"]["score"]) for r in ok if "red" in r["teams"]]),
            "blue_policy": "predictive", "red_policy": args.two_team_red,
            "sum_median": median([float(r["teams"]["blue"]["score"]) + float(r["teams"]["red"]["score"])
                                   for r in ok if "blue" in r["teams"] and "red" in r["teams"]])}
    st = out["strategies"]
    pred, peri = st.get("predictive", {}), st.get("periodic", {})
    stat = st.get("static", {}) or pred
    n = len(seeds)
    out["targets"] = {
        "static4_within_90s": f"{stat.get('static4_within_90s')}/{n} (target >= 9/10)" if stat else None,
        "predictive_median_ge_40000": (pred.get("score_median") or 0) >= 40000 if pred else None,
        "perturbed_ge_80pct": (out["perturbed"].get("predictive", {}).get("ratio_to_unperturbed") or 0) >= 0.8
        if out["perturbed"].get("predictive", {}).get("ratio_to_unperturbed") is not None else None,
        "predictive_beats_periodic": (pred.get("score_median") or 0) > (peri.get("score_median") or 0)
        if pred and peri else None,
    }
    typ = out["realism"].get("typical", {}).get("predictive")
    if typ:
        out["targets"].update({
            "realism_typical_ge_90pct_of_off": (typ.get("ratio_to_off") or 0) >= 0.9,
            "realism_typical_min_ge_46000": (typ.get("score_min") or 0) >= 46000,
            "realism_typical_no_topple": typ.get("toppled_runs") == 0})
    out["config"] = {"seeds": seeds, "strategies": strategies, "duration_s": args.duration, "perturb": args.perturb,
                     "realism": levels,
                     "two_team_seeds": tt_seeds, "speed": args.speed, "logs": str(logs_root)}
    out["wall_time_s"] = round(time.monotonic() - t0, 1)
    print(f"targets: {out['targets']}  wall {out['wall_time_s']} s", flush=True)
    if args.json:
        print(json.dumps(out))
    return 0


def _compact(r: dict[str, Any]) -> dict[str, Any]:
    keep = ("seed", "strategy", "score", "static_stacked", "dynamic_stacked", "toppled", "sim_time_s", "wall_time_s",
            "bench_wall_s", "perturbed", "realism", "excluded", "teams", "strategy_summary", "error", "logs")
    out = {k: r[k] for k in keep if k in r}
    out["t_fourth_static_s"] = None if t_fourth_static(r) == float("inf") else t_fourth_static(r)
    return out
