"""``pickbus tournament`` (:mod:`pickbus.tournament`).

- Pure parts, no processes: entries (labels, unknown built-ins and missing scripts as clear errors),
  seeds, round-robin and bracket pairing, the points and the ranking, and ``--resume`` skipping
  every match whose result exists (nothing is played; a resumed bracket plays its rounds from them);
  the limits wrapper ending a busy loop (SIGXCPU) and an allocation past the memory limit.
- Real processes, real Zenoh, real sim: a two-entry tournament where one entry crashes at import
  and the other loops forever before its ENTER (caught by ``--cpu-limit``) ends with both forfeits
  and their reasons, and writes standings.json/md and index.html; the page renders in headless
  Chromium with no console errors and a standings row per entry.
- One short real match (16 s, lockstep) between the built-in static strategy and the course test
  solution, in which both sides score.
- Fairness under the secure profile (every match's default): an entry that tries to take over the
  other arm's lease and sends that arm a stop and a joint target gets none of them through (the
  sim's command log has no command for the other arm), while its own move lands; the report's
  strip of overview frames covers the match.
- Blame for a wall timeout (:mod:`pickbus.tournament.holds`): the side that held the lockstep clock,
  none when nobody did.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pytest

from pickbus.tournament import report, standings
from pickbus.tournament.holds import ClockHolds
from pickbus.tournament.entries import EntryError, parse_entries, parse_entry
from pickbus.tournament.limits import Limits, limit_reason, wrap
from pickbus.tournament.pairing import (MatchSpec, bracket_round, match_id, pairing_winner, parse_seeds, pending,
                                        round_robin)
from pickbus.tournament.play import Settings, play_match
from pickbus.tournament.run import run_tournament
from pickbus.v1 import lockstep_pb2

ROOT = Path(__file__).resolve().parent.parent
ENTRIES = ROOT / "tests" / "tournament_entries"
SOLUTION = ROOT / "tests" / "course_solution" / "labs" / "final" / "final.py"


def _side(entry: str, score: float, forfeit: str | None = None, stacked: int = 0) -> dict[str, Any]:
    return {"entry": entry, "score": score, "static_stacked": stacked, "dynamic_stacked": 0, "forfeit": forfeit}


def _result(red: dict[str, Any], blue: dict[str, Any], seed: int = 1, void: str | None = None) -> dict[str, Any]:
    return {"id": match_id(seed, red["entry"], blue["entry"]), "seed": seed, "round": 0, "duration_s": 20.0,
            "red": red, "blue": blue, "void": void, "events": [], "scores_over_time": []}


# -- pure ------------------------------------------------------------------------------------------
def test_entries_labels_and_clear_errors(tmp_path: Path) -> None:
    e = parse_entry(f"mine={SOLUTION}")
    assert (e.name, e.kind, e.root) == ("mine", "course", ROOT / "tests" / "course_solution")
    assert parse_entry(str(ROOT / "tests" / "course_solution")).script == SOLUTION   # a folder
    assert parse_entry("builtin:static").name == "builtin-static"
    assert [x.name for x in parse_entries(["builtin:static", "builtin:static"])] == ["builtin-static",
                                                                                    "builtin-static-2"]
    with pytest.raises(EntryError, match="builtin:predictive, builtin:periodic, builtin:static"):
        parse_entry("builtin:nope")
    with pytest.raises(EntryError, match="no such script"):
        parse_entry(f"x={tmp_path / 'missing.py'}")
    with pytest.raises(EntryError, match="at least two"):
        parse_entries(["builtin:static"])
    r = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "tournament", "builtin:nope", "builtin:static"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "valid: builtin:predictive" in r.stderr and "Traceback" not in r.stderr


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


def test_the_limits_wrapper_enforces_cpu_and_memory() -> None:
    """``python -m pickbus.tournament.limits``: the exec wrapper every entry runs under."""
    lim = Limits(cpu_s=1, memory_mb=300, nproc=0)
    spin = subprocess.run(wrap([sys.executable, "-c", "while True: pass"], lim), capture_output=True, text=True,
                          timeout=60)
    assert spin.returncode == -signal.SIGXCPU
    assert "CPU limit (1 CPU s" in str(limit_reason(spin.returncode, spin.stderr, lim))
    hog = subprocess.run(wrap([sys.executable, "-c", "x = bytearray(600 * 2**20)"], lim), capture_output=True,
                         text=True, timeout=60)
    assert hog.returncode == 1 and "MemoryError" in hog.stderr
    assert "memory limit (300 MiB" in str(limit_reason(hog.returncode, hog.stderr, lim))
    ok = subprocess.run(wrap([sys.executable, "-c", "print('fine')"], lim), capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0 and ok.stdout == "fine\n" and limit_reason(0, ok.stdout, lim) is None


# -- real ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def crash_and_loop(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    """A tournament of an entry crashing at import and one looping before ENTER (both colours, seed 1)."""
    out = tmp_path_factory.mktemp("tournament")
    r = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "tournament",
                        f"crash={ENTRIES / 'crash' / 'labs' / 'final' / 'final.py'}",
                        f"loop={ENTRIES / 'loop' / 'labs' / 'final' / 'final.py'}",
                        "--seeds", "1", "--duration", "20", "--cpu-limit", "5", "--start-timeout", "40",
                        "--out", str(out)], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[tournament 1/2]" in r.stderr and "left" in r.stderr   # the progress display
    return out, json.loads(r.stdout.strip().splitlines()[-1])


def test_crashing_and_looping_entries_forfeit_and_the_tournament_ends(
        crash_and_loop: tuple[Path, dict[str, Any]]) -> None:
    out, summary = crash_and_loop
    assert summary["matches"] == 2 and summary["void"] == 0
    assert summary["forfeits"] == {"crashed before ENTER": 2, "exceeded its CPU limit": 2}
    for f in ("standings.json", "standings.md", "index.html"):
        assert (out / f).is_file(), f
    rows = json.loads((out / "standings.json").read_text())
    assert sorted(r["entry"] for r in rows) == ["crash", "loop"] and all(r["forfeits"] == 2 for r in rows)
    for m in (out / "matches").glob("*.json"):
        res = json.loads(m.read_text())
        sides = {res[s]["entry"]: res[s] for s in ("red", "blue")}
        assert "RuntimeError: this entry crashes at import" in sides["crash"]["forfeit"]
        assert "CPU limit" in sides["loop"]["forfeit"] and sides["loop"]["exit"]["describe"] == "killed by SIGXCPU"
        assert any("crashes at import" in ln for ln in sides["crash"]["log_tail"])
    md = (out / "standings.md").read_text()
    assert "| crash |" in md and "| loop |" in md


class _Rows(HTMLParser):
    """Counts the body rows of ``<table id="standings">``."""

    def __init__(self) -> None:
        super().__init__()
        self.in_table = self.in_body = False
        self.rows = 0
        self.svgs = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table" and ("id", "standings") in attrs:
            self.in_table = True
        elif tag == "tbody" and self.in_table:
            self.in_body = True
        elif tag == "tr" and self.in_body:
            self.rows += 1
        elif tag == "svg":
            self.svgs += 1

    def handle_endtag(self, tag: str) -> None:
        if tag == "table":
            self.in_table = self.in_body = False


def test_the_report_renders_in_headless_chromium(crash_and_loop: tuple[Path, dict[str, Any]]) -> None:
    chromium = shutil.which("chromium")
    assert chromium, "Debian's chromium is not installed: apt-get install -y chromium (make setup's test packages)"
    out, summary = crash_and_loop
    page = (out / "index.html").resolve()
    text = page.read_text()
    assert "<script" not in text and "http://" not in text.replace('xmlns="http://www.w3.org/2000/svg"', "")
    r = subprocess.run([chromium, "--headless", "--disable-gpu", "--no-sandbox", "--enable-logging=stderr", "--v=0",
                        f"--user-data-dir={out / 'chromium-profile'}", "--dump-dom", page.as_uri()],
                       capture_output=True, text=True, timeout=60, env={**os.environ, "HOME": str(out)})
    assert r.returncode == 0, r.stderr[-2000:]
    console = [ln for ln in r.stderr.splitlines() if ":CONSOLE" in ln]
    assert not console, console
    rows = _Rows()
    rows.feed(r.stdout)   # the DOM as the browser built it
    assert rows.rows == len(summary["entries"]) == 2
    assert rows.svgs == summary["matches"]   # a score plot per match


def test_a_real_match_between_a_builtin_and_a_course_solution(tmp_path: Path) -> None:
    entries = {e.name: e for e in parse_entries(["builtin:static", f"sol={SOLUTION}"])}
    spec = MatchSpec(match_id(1, "builtin-static", "sol"), 1, "builtin-static", "sol")
    r = play_match(spec, entries, Settings(duration=16.0), tmp_path)
    print({t: (r[t]["score"], r[t]["cpu_s"], r["wall_s"]) for t in ("red", "blue")})
    assert r["final"] and r["void"] is None, r["end"]
    assert r["red"]["forfeit"] is None and r["blue"]["forfeit"] is None, (r["red"]["forfeit"], r["blue"]["forfeit"])
    assert r["red"]["score"] > 0 and r["blue"]["score"] > 0, (r["red"]["score"], r["blue"]["score"])
    assert any(e["kind"] == "stacked" for e in r["events"]) and r["scores_over_time"][-1][0] == pytest.approx(16.0)
    assert not (tmp_path / "blue-sol").exists()   # the entry's copy is gone after the match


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


def test_under_the_secure_profile_an_entry_commands_only_its_own_arm(tmp_path: Path,
                                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    log = tmp_path / "commands.log"
    monkeypatch.setenv("PICKBUS_COMMAND_LOG", str(log))   # the sim: every command it takes, refused ones too
    entries = {e.name: e for e in parse_entries([f"cheat={ENTRIES / 'cheat' / 'labs' / 'final' / 'final.py'}",
                                                 f"idle={ENTRIES / 'idle' / 'labs' / 'final' / 'final.py'}"])}
    spec = MatchSpec(match_id(1, "cheat", "idle"), 1, "cheat", "idle")
    r = play_match(spec, entries, Settings(duration=12.0, overview_frames=4), tmp_path / "work")
    assert r["final"] and r["void"] is None and r["secure"], r["end"]
    tail = "\n".join(r["red"]["log_tail"])
    assert "CHEAT: the blue arm's lease was refused" in tail and "OWN: moved" in tail, tail
    taken = [ln.split()[1:3] for ln in log.read_text().splitlines()]
    assert ["red", "JointTrajectory"] in taken or ["red", "JointTarget"] in taken, taken
    assert not [t for t in taken if t[0] == "blue"], taken   # neither the stop nor the target reached the sim
    assert "IDLE: entered" in "\n".join(r["blue"]["log_tail"])
    assert [round(float(f[0])) for f in r["overview"]] == [0, 3, 6, 9, 12]   # 4 intervals of the 12 s match
    rows = standings.standings(["cheat", "idle"], [r])
    page = report.render(rows, [r], {})
    assert page.count('src="data:image/jpeg;base64,') == 5
