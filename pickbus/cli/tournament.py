"""``pickbus tournament ENTRY... [--seeds 1-3] [--format round-robin|bracket] [--duration 240] [--out DIR] [--resume]``.

Input: entries, each ``[NAME=]PATH`` (a course-style script, e.g. ``mine=~/sol/labs/final/final.py``,
or a folder with ``labs/final/final.py``; run unchanged by the course layer as ``pickbus course run``
runs it) or ``[NAME=]builtin:predictive|periodic|static``; the flags below. Every pairing plays both
colours on every seed: red against blue on one bus, one sim, one turntable, lockstep time. Each
entry runs in its own process, a course entry from its own copy of its repository root, under
resource limits (:mod:`pickbus.tournament.limits`: ``--cpu-limit`` CPU s, ``--memory-limit`` MiB of
address space, ``--nproc-limit`` more processes/threads; 0 = none). An entry that crashes, never
answers ENTER (``--start-timeout``), exceeds a limit, holds the lockstep clock on one tick for
``--hang-timeout`` wall s, or makes a match run past ``--match-timeout`` (the lockstep clock waited
for it a third of that time or more) forfeits that match (a loss), the reason in the report; nothing it does
stops the tournament. Every match runs under the secure profile (``--insecure``: not): each side
authenticates as ``strategy-<colour>`` and may command only its own arm.

Output in ``--out``: ``standings.json``, ``standings.md``, ``index.html`` (self-contained),
``matches/<id>.json`` per match, ``summary.json``, logs under ``work/``. ``--resume`` skips the
matches whose ``matches/<id>.json`` exists. Progress on stderr; the last stdout line is the summary
as one JSON object. Exit code 0 when every match was played (forfeits included), 1 on bad input.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from pickbus.cli.watch import progress
from pickbus.launch import interrupt_on_term
from pickbus.tournament.entries import BUILTINS, EntryError, parse_entries
from pickbus.tournament.limits import DEFAULTS, Limits
from pickbus.tournament.pairing import parse_seeds
from pickbus.tournament.play import Settings
from pickbus.tournament.run import FORMATS, run_tournament
from pickbus.tournament.strip import FRAMES

HELP = ("Play course scripts and built-in strategies against each other (both colours, every seed, lockstep): "
        "standings, per-match JSON and an HTML report.")


def add_limit_arguments(parser: argparse.ArgumentParser) -> None:
    """The match settings ``pickbus tournament`` and ``pickbus bench tournament`` share."""
    parser.add_argument("--duration", type=float, default=240.0, help="match length, sim s (default %(default)s)")
    parser.add_argument("--cpu-limit", type=int, default=DEFAULTS.cpu_s,
                        help="CPU seconds an entry's process may use per match (SIGXCPU; 0: none; default %(default)s)")
    parser.add_argument("--memory-limit", type=int, default=DEFAULTS.memory_mb,
                        help="address space of an entry's process, MiB (0: none; default %(default)s)")
    parser.add_argument("--nproc-limit", type=int, default=DEFAULTS.nproc,
                        help="processes/threads an entry may add (RLIMIT_NPROC; not enforced for root; "
                             "0: none; default %(default)s)")
    parser.add_argument("--start-timeout", type=float, default=60.0,
                        help="wall s an entry has to get ready (a course script: to its ENTER) (default %(default)s)")
    parser.add_argument("--match-timeout", type=float, default=0.0,
                        help="wall s a match may take (0: start timeout + 120 + 10 x duration)")
    parser.add_argument("--hang-timeout", type=float, default=60.0,
                        help="wall s an entry may hold the lockstep clock on one tick before it forfeits as hung "
                             "(default %(default)s)")
    parser.add_argument("--lockstep-grace", type=float, default=5.0,
                        help="wall s a silent participant holds the lockstep clock before it is dropped")
    parser.add_argument("--insecure", dest="secure", action="store_false",
                        help="play without the secure profile (by default every match runs under it: each side "
                             "authenticates as strategy-<colour> and the ACL lets it command only its own arm)")
    parser.add_argument("--overview-frames", type=int, default=FRAMES,
                        help="intervals of a match in the report's strip of overview frames (0: no strip; "
                             "default %(default)s)")


def settings_from(args: argparse.Namespace) -> Settings:
    if args.duration <= 0:
        raise SystemExit(f"--duration {args.duration}: must be > 0")
    return Settings(duration=args.duration, limits=Limits(args.cpu_limit, args.memory_limit, args.nproc_limit),
                    start_timeout=args.start_timeout, lockstep_grace=args.lockstep_grace,
                    match_timeout=args.match_timeout, hang_timeout=args.hang_timeout, secure=args.secure,
                    overview_frames=max(0, args.overview_frames))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("entries", nargs="+", metavar="ENTRY",
                        help="[NAME=]PATH/TO/final.py (or a folder with labs/final/final.py) or [NAME=]builtin:"
                             + "|".join(BUILTINS))
    parser.add_argument("--seeds", default="1-3", help="world seeds: N, A-B or a comma list (default %(default)s)")
    parser.add_argument("--format", default="round-robin", choices=FORMATS,
                        help="round-robin: every pair; bracket: single elimination in entry order "
                             "(default %(default)s)")
    parser.add_argument("--out", default=None, help="output folder (default: runs/tournament-<time>)")
    parser.add_argument("--resume", action="store_true", help="skip the matches whose result JSON exists in --out")
    add_limit_arguments(parser)


def run(args: argparse.Namespace) -> int:
    try:
        entries = parse_entries(args.entries)
        seeds = parse_seeds(args.seeds)
    except (EntryError, ValueError) as exc:
        raise SystemExit(f"pickbus tournament: error: {exc}") from None
    settings = settings_from(args)
    out = Path(args.out or f"runs/tournament-{time.strftime('%Y%m%d-%H%M%S')}").expanduser().resolve()
    if args.resume and not (out / "matches").is_dir():
        progress(f"[tournament] --resume: nothing to resume in {out}, starting afresh")
    progress(f"[tournament] {len(entries)} entries, seeds {','.join(map(str, seeds))}, {args.format}, "
             f"{settings.duration:g} s matches; output in {out}")
    with interrupt_on_term():   # SIGTERM stops the running match's services like Ctrl-C
        summary = run_tournament(entries, seeds, args.format, settings, out, resume=args.resume, say=progress)
    progress(f"[tournament] done in {summary['wall_s']:.0f} s: {out / 'index.html'}")
    print(json.dumps(summary))
    return 0
