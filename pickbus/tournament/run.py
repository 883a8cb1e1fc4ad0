"""A whole tournament: the matches played one at a time, resumable, with progress and outputs.

Input: the entries, the seeds, the format (``round-robin`` | ``bracket``), :class:`~.play.Settings`,
the output folder and ``resume`` (a match whose JSON exists, for the same duration, is not played
again). Output in the folder: ``matches/<id>.json`` per match (written
as each ends), ``standings.json``, ``standings.md`` and ``index.html`` (rewritten after each
match, so a stopped tournament leaves its partial standings), logs under ``work/<id>/logs``; and
the summary dict :func:`run_tournament` returns (the CLI's last stdout line). Progress (matches
done of total, the one running, an estimate of the time left) goes to ``say`` (stderr).
"""

from __future__ import annotations

import json
import re
import time
from pathlib import Path
from typing import Any, Callable, Sequence

from pickbus.tournament import report, standings
from pickbus.tournament.entries import Entry, EntryError
from pickbus.tournament.pairing import MatchSpec, bracket_round, pairing_winner, round_robin
from pickbus.tournament.play import Settings, play_match, void_result

__all__ = ["run_tournament", "FORMATS", "reason_kind"]

FORMATS = ("round-robin", "bracket")


def reason_kind(reason: str) -> str:
    """A forfeit reason without its details (``crashed at t=3.1 s: X`` -> ``crashed during the match``)."""
    if reason.startswith("crashed at t="):
        return "crashed during the match"
    return re.split(r"[:(]", reason, maxsplit=1)[0].strip()


def _fmt_s(s: float) -> str:
    s = max(0, int(s))
    return f"{s // 3600}h{s % 3600 // 60:02d}m" if s >= 3600 else f"{s // 60}m{s % 60:02d}s"


class _Progress:
    def __init__(self, total: int, settings: Settings, say: Callable[[str], None]) -> None:
        self.total, self.say, self.done = total, say, 0
        self.walls: list[float] = []
        self.guess = 30.0 + 1.6 * settings.duration   # wall s per match before one has been played

    def eta(self) -> str:
        per = sum(self.walls) / len(self.walls) if self.walls else self.guess
        return _fmt_s(per * (self.total - self.done)) + ("" if self.walls else " (guess)")

    def start(self, m: MatchSpec) -> None:
        self.say(f"[tournament {self.done}/{self.total}] playing {m.id}: {m.red} (red) vs {m.blue} (blue), "
                 f"seed {m.seed}; about {self.eta()} left")

    def end(self, m: MatchSpec, r: dict[str, Any], wall: float | None) -> None:
        self.done += 1
        if wall is not None:
            self.walls.append(wall)
        red, blue = r["red"], r["blue"]
        ff = "".join(f"; {s} forfeits: {r[s]['forfeit']}" for s in ("red", "blue") if r[s].get("forfeit"))
        how = "resumed" if wall is None else f"{wall:.0f} wall s"
        self.say(f"[tournament {self.done}/{self.total}] {m.id}: {red['entry']} {red['score']:.1f} : "
                 f"{blue['score']:.1f} {blue['entry']} ({how}){ff}; about {self.eta()} left")


def run_tournament(entries: Sequence[Entry], seeds: Sequence[int], fmt: str, settings: Settings, out: Path,
                   resume: bool = False, say: Callable[[str], None] = print) -> dict[str, Any]:
    """Play the tournament (see the module doc); its summary."""
    if fmt not in FORMATS:
        raise EntryError(f"--format {fmt!r}: valid: {', '.join(FORMATS)}")
    t0 = time.monotonic()
    by_name = {e.name: e for e in entries}
    names = [e.name for e in entries]
    mdir = out / "matches"
    mdir.mkdir(parents=True, exist_ok=True)
    results: list[dict[str, Any]] = []
    counts = {"played": 0, "resumed": 0}
    per_pairing = 2 * len(seeds)
    n_pairings = len(names) * (len(names) - 1) // 2 if fmt == "round-robin" else len(names) - 1
    prog = _Progress(n_pairings * per_pairing, settings, say)
    meta = {"format": fmt, "seeds": ",".join(map(str, seeds)), "duration": f"{settings.duration:g} s",
            "clock": "lockstep",
            "profile": "secure (each side commands only its own arm)" if settings.secure else "insecure", "entries": " ".join(f"{e.name}={e.describe()}" for e in entries)}

    def write_outputs() -> list[standings.Row]:
        rows = standings.standings(names, results)
        (out / "standings.json").write_text(json.dumps(standings.to_json(rows), indent=1) + "\n")
        (out / "standings.md").write_text(standings.to_markdown(rows))
        (out / "index.html").write_text(report.render(rows, results, meta))
        return rows

    def play(specs: Sequence[MatchSpec]) -> None:
        for m in specs:
            path = mdir / f"{m.id}.json"
            if resume and path.is_file():
                try:
                    r = json.loads(path.read_text())
                except ValueError:
                    r = None
                    say(f"[tournament] {path}: unreadable, playing the match again")
                if r is not None and float(r.get("duration_s", -1)) != settings.duration:
                    say(f"[tournament] {path}: played for {r.get('duration_s')} s, not {settings.duration:g} s: "
                        "playing the match again")
                elif r is not None:
                    results.append(r)
                    counts["resumed"] += 1
                    prog.end(m, r, None)
                    continue
            prog.start(m)
            t = time.monotonic()
            try:
                r = play_match(m, by_name, settings, out / "work" / m.id)
            except Exception as exc:   # a pickbus bug must not end the tournament: the match is void
                r = void_result(m, by_name, settings, f"{type(exc).__name__}: {exc}")
            tmp = path.with_suffix(".json.tmp")
            tmp.write_text(json.dumps(r, indent=1) + "\n")
            tmp.replace(path)
            results.append(r)
            counts["played"] += 1
            prog.end(m, r, time.monotonic() - t)
            write_outputs()

    bracket: list[dict[str, Any]] = []
    if fmt == "round-robin":
        play(round_robin(names, seeds))
    else:
        alive, rnd = list(names), 1
        while len(alive) > 1:
            pairs, byes, specs = bracket_round(alive, seeds, rnd)
            play(specs)
            through = set(byes) | {pairing_winner(a, b, results, names) for a, b in pairs}
            bracket.append({"round": rnd, "pairs": [list(p) for p in pairs], "byes": byes,
                            "through": [n for n in alive if n in through]})
            alive, rnd = [n for n in alive if n in through], rnd + 1
        meta["winner"] = alive[0]
    rows = write_outputs()
    forfeits: dict[str, int] = {}
    for r in results:
        for side in ("red", "blue"):
            why = r[side].get("forfeit")
            if why:
                k = reason_kind(str(why))
                forfeits[k] = forfeits.get(k, 0) + 1
    summary: dict[str, Any] = {
        "entries": [e.to_json() for e in entries], "format": fmt, "seeds": list(seeds),
        "duration_s": settings.duration, "matches": len(results), **counts,
        "void": sum(1 for r in results if r.get("void")), "forfeits": forfeits,
        "wall_s": round(time.monotonic() - t0, 1), "standings": standings.to_json(rows),
        "scores": {r["id"]: [r["red"]["score"], r["blue"]["score"]] for r in results}, "out": str(out)}
    if bracket:
        summary["bracket"] = bracket
        summary["winner"] = meta["winner"]
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary
