"""Standings from match results.

Input: match result dicts (:mod:`.play`'s JSON: ``red`` / ``blue`` each with ``entry``, ``score``,
``static_stacked``, ``dynamic_stacked``, ``forfeit``) and the entry names. Output: the outcome of a
match (:func:`decide`: a side that forfeits loses; both forfeiting, both lose; else the higher
score wins, equal scores draw; a ``void`` match, where pickbus itself failed, does not count), the
points (3 win, 1 draw, 0 loss), and :func:`standings`: one :class:`Row` per entry, ranked by
points, then total score, then wins (entries equal in all three share a rank, listed in entry
order); as JSON (:func:`to_json`) and Markdown (:func:`to_markdown`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

__all__ = ["POINTS", "Row", "decide", "side_points", "standings", "to_json", "to_markdown"]

#: points for a win, a draw, a loss
POINTS = {"win": 3, "draw": 1, "loss": 0}


def decide(red_score: float, blue_score: float, red_forfeit: str | None, blue_forfeit: str | None) -> dict[str, str]:
    """Each side's result ("win" | "draw" | "loss"): forfeits first, then the scores (to 0.1)."""
    if red_forfeit or blue_forfeit:
        return {"red": "loss" if red_forfeit else "win", "blue": "loss" if blue_forfeit else "win"}
    r, b = round(red_score, 1), round(blue_score, 1)
    if r == b:
        return {"red": "draw", "blue": "draw"}
    return {"red": "win", "blue": "loss"} if r > b else {"red": "loss", "blue": "win"}


def _result_of(result: Mapping[str, Any], side: str) -> str:
    red, blue = result["red"], result["blue"]
    return decide(float(red.get("score") or 0.0), float(blue.get("score") or 0.0),
                  red.get("forfeit"), blue.get("forfeit"))[side]


def side_points(result: Mapping[str, Any], side: str) -> int:
    """The points ``side`` (red | blue) took from ``result``."""
    return POINTS[_result_of(result, side)]


@dataclass
class Row:
    """One entry's line of the standings."""

    rank: int
    entry: str
    played: int = 0
    wins: int = 0
    draws: int = 0
    losses: int = 0
    points: int = 0
    score: float = 0.0
    stacked: int = 0
    forfeits: int = 0


def standings(names: Sequence[str], results: Sequence[Mapping[str, Any]]) -> list[Row]:
    """The ranked standings of ``names`` over ``results`` (every entry has a row, played or not)."""
    rows = {n: Row(0, n) for n in names}
    for res in results:
        if res.get("void"):   # pickbus failed, not a side: the match does not count
            continue
        for side in ("red", "blue"):
            s = res[side]
            row = rows.get(s["entry"])
            if row is None:
                continue
            outcome = _result_of(res, side)
            row.played += 1
            row.wins += outcome == "win"
            row.draws += outcome == "draw"
            row.losses += outcome == "loss"
            row.points += POINTS[outcome]
            row.score = round(row.score + float(s.get("score") or 0.0), 1)
            row.stacked += int(s.get("static_stacked") or 0) + int(s.get("dynamic_stacked") or 0)
            row.forfeits += bool(s.get("forfeit"))
    order = list(names)

    def merit(r: Row) -> tuple[int, float, int]:
        return (-r.points, -r.score, -r.wins)

    ranked = sorted(rows.values(), key=lambda r: (*merit(r), order.index(r.entry)))
    for i, r in enumerate(ranked):
        r.rank = ranked[i - 1].rank if i and merit(ranked[i - 1]) == merit(r) else i + 1   # a tie shares its rank
    return ranked


def to_json(rows: Sequence[Row]) -> list[dict[str, Any]]:
    return [asdict(r) for r in rows]


def to_markdown(rows: Sequence[Row]) -> str:
    head = "| rank | entry | played | W | D | L | points | total score | blocks stacked | forfeits |\n"
    head += "|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|\n"
    body = "".join(f"| {r.rank} | {r.entry} | {r.played} | {r.wins} | {r.draws} | {r.losses} | {r.points} | "
                   f"{r.score:.1f} | {r.stacked} | {r.forfeits} |\n" for r in rows)
    return "# Standings\n\n" + head + body
