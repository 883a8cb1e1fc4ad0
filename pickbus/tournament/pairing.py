"""Which matches a tournament plays.

Input: entry names (in seeding order), the seeds (``--seeds 1-3`` / ``1,4,7``: :func:`parse_seeds`),
and for a bracket the results so far. Output: :class:`MatchSpec` lists: every pairing on every seed
in both colours (A red against B blue, then B red against A blue). :func:`round_robin` pairs every
entry with every other; :func:`bracket_round` pairs the entries still in a single-elimination
bracket (the first seed against the last, byes to the top seeds when the field is not a power of
two), and :func:`pairing_winner` says who goes through (points, then total score, then seed).
A match's id names its seed and colours, so a resumed or a repeated tournament finds it again.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from pickbus.tournament.entries import EntryError

__all__ = ["MatchSpec", "parse_seeds", "round_robin", "bracket_round", "pairing_winner", "match_id", "pending"]


@dataclass(frozen=True)
class MatchSpec:
    """One match: ``red`` and ``blue`` entry names on ``seed``; ``round`` (bracket rounds from 1, 0
    in a round robin)."""

    id: str
    seed: int
    red: str
    blue: str
    round: int = 0


def parse_seeds(text: str) -> list[int]:
    """``"1-3"`` -> [1, 2, 3]; ``"1,4,7"`` -> [1, 4, 7]; ``"5"`` -> [5]; ValueError otherwise."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m:
            raise EntryError(f"--seeds {text!r}: use N, A-B or a comma list (e.g. 1-3, 1,4,7)")
        a, b = int(m.group(1)), int(m.group(2) or m.group(1))
        if b < a:
            raise EntryError(f"--seeds {text!r}: {a}-{b} is empty")
        out += [s for s in range(a, b + 1) if s not in out]
    return out


def match_id(seed: int, red: str, blue: str) -> str:
    """The file-name-safe id of a match (its result is ``matches/<id>.json``)."""
    return f"s{seed}_{red}_vs_{blue}"


def _both_colours(a: str, b: str, seeds: Sequence[int], rnd: int) -> list[MatchSpec]:
    return [MatchSpec(match_id(s, r, bl), s, r, bl, rnd) for s in seeds for r, bl in ((a, b), (b, a))]


def round_robin(names: Sequence[str], seeds: Sequence[int]) -> list[MatchSpec]:
    """Every pair of ``names`` on every seed in both colours (in entry order)."""
    return [m for i, a in enumerate(names) for b in names[i + 1:] for m in _both_colours(a, b, seeds, 0)]


def bracket_round(alive: Sequence[str], seeds: Sequence[int], rnd: int) -> tuple[list[tuple[str, str]], list[str],
                                                                                 list[MatchSpec]]:
    """One single-elimination round of ``alive`` (in seeding order): its pairings, its byes (who goes
    through unplayed), and its matches."""
    size = 1
    while size < len(alive):
        size *= 2
    slots: list[str | None] = list(alive) + [None] * (size - len(alive))
    pairs: list[tuple[str, str]] = []
    byes: list[str] = []
    for i in range(size // 2):
        a, b = slots[i], slots[size - 1 - i]
        if a is not None and b is not None:
            pairs.append((a, b))
        elif a is not None:
            byes.append(a)
    return pairs, byes, [m for a, b in pairs for m in _both_colours(a, b, seeds, rnd)]


def pairing_winner(a: str, b: str, results: Sequence[Mapping[str, Any]], order: Sequence[str]) -> str:
    """Who of ``a`` and ``b`` goes through, from the results of their matches: more points (3/1/0),
    then more total score, then the better seed (earlier in ``order``)."""
    from pickbus.tournament.standings import side_points

    pts = {a: 0, b: 0}
    score = {a: 0.0, b: 0.0}
    for r in results:
        if {r["red"]["entry"], r["blue"]["entry"]} != {a, b} or r.get("void"):
            continue
        for side in ("red", "blue"):
            name = r[side]["entry"]
            pts[name] += side_points(r, side)
            score[name] += float(r[side].get("score") or 0.0)
    return min((a, b), key=lambda n: (-pts[n], -score[n], order.index(n)))


def pending(specs: Sequence[MatchSpec], done: set[str]) -> list[MatchSpec]:
    """The matches of ``specs`` whose id is not in ``done`` (``--resume``)."""
    return [m for m in specs if m.id not in done]
