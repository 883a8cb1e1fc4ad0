"""Figures over ``pickbus match`` results, for ``pickbus bench match`` and its tests: the seed
ranges (:func:`parse_seeds`), the strategy's final ``summary`` log record (:func:`read_summary`),
when the 4th static block was stacked (:func:`t_fourth_static`) and the aggregate of one
strategy's runs (:func:`aggregate`)."""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any

__all__ = ["parse_seeds", "read_summary", "t_fourth_static", "median", "aggregate"]


def parse_seeds(text: str) -> list[int]:
    """``"1-10,12"`` -> [1, ..., 10, 12]; raises ValueError on nonsense."""
    out: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        if "-" in part:
            a, b = part.split("-", 1)
            lo, hi = int(a), int(b)
            if hi < lo:
                raise ValueError(f"seed range {part!r} is empty")
            out.extend(range(lo, hi + 1))
        else:
            out.append(int(part))
    if any(s < 0 for s in out):
        raise ValueError("seeds must be >= 0")
    return out


def read_summary(log_path: Path) -> dict[str, Any]:
    """The last ``strategy summary`` record of a strategy log (JSON lines), or {}."""
    out: dict[str, Any] = {}
    try:
        with open(log_path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if '"summary"' not in line:
                    continue
                try:
                    d = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if d.get("event") == "summary":
                    out = d
    except OSError:
        pass
    return out


def t_fourth_static(r: dict[str, Any], team: str = "blue") -> float:
    """Sim time (s) at which the referee first saw 4 static blocks on the stack (inf if never);
    from the match's "stacked" events, else the strategy's own summary."""
    seen: set[str] = set()
    for e in sorted((e for e in r.get("events", []) if e.get("team") == team), key=lambda e: e.get("t", 0.0)):
        if e.get("kind") == "stacked" and str(e.get("block", "")).startswith("static"):
            seen.add(e["block"])
            if len(seen) >= 4:
                return float(e["t"])
    if r.get("events"):
        return float("inf")
    t = (r.get("strategy_summary") or {}).get(team, {}).get("t_fourth_static_s")
    return float(t) if t is not None else float("inf")


def median(xs: list[float]) -> float | None:
    return float(statistics.median(xs)) if xs else None


def aggregate(runs: list[dict[str, Any]], duration_s: float) -> dict[str, Any]:
    """Figures over the runs of one strategy (blue's result in each)."""
    ok = [r for r in runs if "score" in r]
    scores = [float(r["score"]) for r in ok]
    t4v = [t for t in (t_fourth_static(r) for r in ok) if t != float("inf")]
    fails = [int(r["strategy_summary"]["blue"].get("grasp_failures") or 0) for r in ok if r.get("strategy_summary")]
    return {
        "runs_ok": len(ok), "runs": len(runs),
        "score_median": median(scores), "score_min": min(scores) if scores else None,
        "score_max": max(scores) if scores else None,
        "static_stacked_median": median([float(r["static_stacked"]) for r in ok]),
        "dynamic_stacked_median": median([float(r["dynamic_stacked"]) for r in ok]),
        "static_stacked": [r.get("static_stacked") for r in ok],
        "dynamic_stacked": [r.get("dynamic_stacked") for r in ok],
        "failed_grasps": sum(fails), "failed_grasps_per_run": fails,
        "toppled_runs": sum(1 for r in ok if r.get("toppled")),
        "t_fourth_static_median_s": median(t4v),
        "static4_within_90s": sum(1 for r in ok if t_fourth_static(r) <= 90.0),
        "duration_s": duration_s,
        "scores": scores,
        "excluded": [r.get("excluded", []) for r in ok],
    }
