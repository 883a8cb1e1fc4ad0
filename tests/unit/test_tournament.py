"""``pickbus tournament``'s pure parts (:mod:`pickbus.tournament`), no processes: seeds,
round-robin and bracket pairing, the points and the ranking, ``--resume`` skipping every match
whose result exists (nothing is played; a resumed bracket plays its rounds from them), and blame for
a wall timeout (:mod:`pickbus.tournament.holds`): the side that held the lockstep clock, none when
nobody did. Entries, the limits wrapper and real tournaments and matches:
tests/system/test_tournament.py."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from pickbus.tournament import standings
from pickbus.tournament.entries import parse_entries
from pickbus.tournament.holds import ClockHolds
from pickbus.tournament.pairing import (MatchSpec, bracket_round, match_id, pairing_winner, parse_seeds, pending,
                                        round_robin)
from pickbus.tournament.play import Settings
from pickbus.tournament.run import run_tournament
from pickbus.v1 import lockstep_pb2


def _side(entry: str, score: float, forfeit: str | None = None, stacked: int = 0) -> dict[str, Any]:
    return {"entry": entry, "score": score, "static_stacked": stacked, "dynamic_stacked": 0, "forfeit": forfeit}


def _result(red: dict[str, Any], blue: dict[str, Any], seed: int = 1, void: str | None = None) -> dict[str, Any]:
    return {"id": match_id(seed, red["entry"], blue["entry"]), "seed": seed, "round": 0, "duration_s": 20.0,
            "red": red, "blue": blue, "void": void, "events": [], "scores_over_time": []}


def test_seeds_and_pairing() -> None:
    assert parse_seeds("1-3") == [1, 2, 3] and parse_seeds("1,4,7") == [1, 4, 7] and parse_seeds("5") == [5]
    with pytest.raises(ValueError):
        parse_seeds("3-1")
    ms = round_robin(["a", "b", "c"], [1, 2])
    assert len(ms) == 3 * 2 * 2 and len({m.id for m in ms}) == len(ms)
    for x, y in (("a", "b"), ("a", "c"), ("b", "c")):   # every pairing, both colours, every seed
        for s in (1, 2):
            assert MatchSpec(match_id(s, x, y), s, x, y) in ms and MatchSpec(match_id(s, y, x), s, y, x) in ms
    pairs, byes, specs = bracket_round(["a", "b", "c", "d", "e"], [1], 1)
    assert pairs == [("d", "e")] and byes == ["a", "b", "c"] and len(specs) == 2
    assert bracket_round(["a", "b", "c", "d"], [1], 1)[0] == [("a", "d"), ("b", "c")]
    assert pending(ms, {ms[0].id}) == ms[1:]


def test_points_and_ranking() -> None:
    results = [
        _result(_side("a", 300.0, stacked=2), _side("b", 100.0, stacked=1)),          # a wins
        _result(_side("b", 50.0), _side("a", 50.0)),                                   # draw
        _result(_side("c", 0.0, "crashed before ENTER: X"), _side("a", 0.0)),           # c forfeits: a wins
        _result(_side("b", 500.0, "exceeded its CPU limit"), _side("c", 10.0)),         # b forfeits despite its score
        _result(_side("c", 0.0, "x"), _side("b", 0.0, "y")),                            # both forfeit: both lose
        _result(_side("a", 0.0), _side("c", 999.0), void="pickbus failed"),            # void: does not count
    ]
    assert standings.decide(1.0, 1.04, None, None) == {"red": "draw", "blue": "draw"}
    rows = {r.entry: r for r in standings.standings(["a", "b", "c"], results)}
    a, b, c = rows["a"], rows["b"], rows["c"]
    assert (a.wins, a.draws, a.losses, a.points, a.score, a.stacked, a.forfeits) == (2, 1, 0, 7, 350.0, 2, 0)
    assert (b.wins, b.draws, b.losses, b.points, b.forfeits) == (0, 1, 3, 1, 2)
    assert (c.wins, c.losses, c.points, c.forfeits, c.played) == (1, 2, 3, 2, 3)
    assert [r.entry for r in standings.standings(["a", "b", "c"], results)] == ["a", "c", "b"]
    assert "| 1 | a | 3 | 2 | 1 | 0 | 7 |" in standings.to_markdown(standings.standings(["a", "b", "c"], results))
    assert pairing_winner("a", "b", results, ["a", "b", "c"]) == "a"
    tie = [_result(_side("x", 10.0), _side("y", 10.0))]
    assert [(r.rank, r.entry) for r in standings.standings(["x", "y", "z"], tie)] == [(1, "x"), (1, "y"), (3, "z")]
    assert pairing_winner("y", "x", tie, ["x", "y"]) == "x"    # equal points and score: the better seed


def test_resume_skips_matches_with_results(tmp_path: Path) -> None:
    entries = parse_entries(["builtin:static", "builtin:periodic"])
    names = [e.name for e in entries]
    (tmp_path / "matches").mkdir()
    for m in round_robin(names, [1]):
        r = _result(_side(m.red, 100.0 if m.red == names[0] else 0.0), _side(m.blue, 0.0))
        (tmp_path / "matches" / f"{m.id}.json").write_text(json.dumps(r))
    said: list[str] = []
    out = run_tournament(entries, [1], "round-robin", Settings(duration=20.0), tmp_path, resume=True,
                         say=said.append)
    assert (out["played"], out["resumed"], out["matches"]) == (0, 2, 2)
    assert [r["entry"] for r in out["standings"]] == names and out["standings"][0]["points"] == 4
    assert all((tmp_path / f).is_file() for f in ("standings.json", "standings.md", "index.html"))
    assert any("resumed" in s and "[tournament 2/2]" in s for s in said)


def test_a_bracket_resumed_plays_its_rounds_from_the_results(tmp_path: Path) -> None:
    entries = parse_entries(["a=builtin:static", "b=builtin:periodic", "c=builtin:predictive"])
    (tmp_path / "matches").mkdir()
    wins = {"a": 10.0, "b": 5.0, "c": 7.0}   # the higher wins every match it plays
    for x in "abc":
        for y in "abc":
            if x != y:
                r = _result(_side(x, wins[x]), _side(y, wins[y]))
                (tmp_path / "matches" / f"{r['id']}.json").write_text(json.dumps(r))
    out = run_tournament(entries, [1], "bracket", Settings(duration=20.0), tmp_path, resume=True, say=lambda s: None)
    assert out["played"] == 0 and out["resumed"] == 4 and out["winner"] == "a"
    assert out["bracket"][0] == {"round": 1, "pairs": [["b", "c"]], "byes": ["a"], "through": ["a", "c"]}
    assert out["bracket"][1]["pairs"] == [["a", "c"]]


def _state(tick_s: float, perception: str = "", **holding: str) -> lockstep_pb2.LockstepState:
    m = lockstep_pb2.LockstepState(tick_ns=int(tick_s * 1e9))
    for team in ("red", "blue"):
        m.participants.add(participant=f"strategy-{team}", in_barrier=True, holding_for=holding.get(team, ""))
    m.participants.add(participant="perception-blue", in_barrier=True, holding_for=perception)
    return m


def test_a_wall_timeout_is_blamed_on_the_side_that_held_the_clock() -> None:
    slow = ClockHolds(hang_timeout=60.0)
    for i in range(100):   # red computes on every tick for 100 wall s (each tick under the hang timeout)
        slow.on_state(_state(0.02 * (i // 5), "busy at this tick" if i % 10 < 2 else "", red="busy at this tick",
                             blue="a reply on its way (q1)"), float(i))
    assert not slow.hangs and slow.held_s["red"] == pytest.approx(99.0) and "blue" not in slow.held_s
    assert slow.held_s["perception-blue"] == pytest.approx(10.0)
    assert set(slow.blame(120.0)) == {"red"} and "waited for it 99 of the match's 120" in slow.blame(120.0)["red"]
    loaded = ClockHolds(hang_timeout=60.0)   # a loaded machine: pickbus's own services are as slow as red
    for i in range(100):
        loaded.on_state(_state(0.02 * (i // 5), "busy at this tick", red="busy at this tick"), float(i))
    assert loaded.blame(120.0) == {}
    nobody = ClockHolds(hang_timeout=60.0)   # a slow machine: only pickbus's own services hold the clock
    for i in range(100):
        nobody.on_state(_state(0.02 * i, "busy at this tick", red="busy at this tick" if i % 10 == 0 else ""), float(i))
    assert nobody.blame(120.0) == {}
    hung = ClockHolds(hang_timeout=30.0)
    for i in range(40):
        hung.on_state(_state(5.0, blue="busy at this tick"), float(i))
    assert set(hung.hangs) == {"blue"} and "t=5.0 s" in hung.hangs["blue"]
