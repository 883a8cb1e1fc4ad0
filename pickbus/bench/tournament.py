"""``pickbus bench tournament [ENTRY...] --json``: a round robin, 1 seed, both colours, played twice.

Input: entries (default: the test solution ``tests/course_solution`` when this is a checkout, and
the three built-ins), ``--seed``, the tournament's match settings. Output: the JSON line with
``entries``, ``matches``, ``forfeits`` (by reason), ``wall_s`` (the first run), ``standings``
(list), ``identical_on_rerun`` (the second run gave the same standings and the same scores),
``wall_s_rerun``, ``scores`` and the output folder.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from pickbus.cli.tournament import add_limit_arguments, settings_from
from pickbus.cli.watch import progress
from pickbus.tournament.entries import BUILTINS, EntryError, parse_entries
from pickbus.tournament.run import run_tournament

HELP = ("A round robin of the given (or default) entries, 1 seed, both colours, played twice: standings, forfeits, "
        "rerun identity.")

_SOLUTION = Path(__file__).resolve().parents[2] / "tests" / "course_solution" / "labs" / "final" / "final.py"


def default_entries() -> list[str]:
    sol = [f"test-solution={_SOLUTION}"] if _SOLUTION.is_file() else []
    return sol + [f"builtin:{b}" for b in BUILTINS]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("entries", nargs="*", metavar="ENTRY", help="entries as for pickbus tournament "
                                                                     "(default: the test solution and the built-ins)")
    parser.add_argument("--seed", type=int, default=1, help="the one world seed (default %(default)s)")
    parser.add_argument("--out", default=None, help="folder for both runs (default: a temp folder)")
    parser.add_argument("--no-rerun", action="store_true", help="play once (identical_on_rerun: null)")
    parser.add_argument("--json", action="store_true", help="(the JSON line is always printed last)")
    add_limit_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        entries = parse_entries(args.entries or default_entries())
    except EntryError as exc:
        raise SystemExit(f"pickbus bench tournament: error: {exc}") from None
    settings = settings_from(args)
    out = Path(args.out).resolve() if args.out else Path(tempfile.mkdtemp(prefix="pickbus-bench-tournament-"))
    first = run_tournament(entries, [args.seed], "round-robin", settings, out / "run1", say=progress)
    same: bool | None = None
    wall2: float | None = None
    if not args.no_rerun:
        second = run_tournament(entries, [args.seed], "round-robin", settings, out / "run2", say=progress)
        same = first["standings"] == second["standings"] and first["scores"] == second["scores"]
        wall2 = second["wall_s"]
        if not same:
            progress(f"not identical on rerun: {first['scores']} vs {second['scores']}")
    for row in first["standings"]:
        progress(f"{row['rank']}. {row['entry']}: {row['points']} pts, W{row['wins']} D{row['draws']} "
                 f"L{row['losses']}, score {row['score']:.1f}, {row['stacked']} stacked, {row['forfeits']} forfeits")
    print(json.dumps({"entries": [e["name"] for e in first["entries"]], "matches": first["matches"],
                      "forfeits": first["forfeits"], "wall_s": first["wall_s"], "standings": first["standings"],
                      "identical_on_rerun": same, "wall_s_rerun": wall2, "duration_s": settings.duration,
                      "seed": args.seed, "scores": first["scores"], "void": first["void"], "out": str(out)}))
    return 0
