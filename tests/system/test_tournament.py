"""``pickbus tournament`` (:mod:`pickbus.tournament`).

- No sim: entries (labels, unknown built-ins and missing scripts as clear errors, and the CLI
  refusing one in a line); the limits wrapper ending a busy loop (SIGXCPU) and an allocation past
  the memory limit (each a process of its own).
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

The pure parts, no processes (seeds, pairing, points and ranking, ``--resume``, blame for a wall
timeout): tests/unit/test_tournament.py.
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

from pickbus.testing.match_runner import MatchRunner
from pickbus.tournament import report, standings
from pickbus.tournament.entries import EntryError, parse_entries, parse_entry
from pickbus.tournament.limits import Limits, limit_reason, wrap
from pickbus.tournament.pairing import MatchSpec, match_id
from pickbus.tournament.play import Settings, play_match

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

ROOT = Path(__file__).resolve().parents[2]
ENTRIES = ROOT / "tests" / "tournament_entries"
SOLUTION = ROOT / "tests" / "course_solution" / "labs" / "final" / "final.py"


# -- no sim ----------------------------------------------------------------------------------------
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
    r = MatchRunner(timeout_s=240.0).run(["tournament", f"crash={ENTRIES / 'crash' / 'labs' / 'final' / 'final.py'}",
                                          f"loop={ENTRIES / 'loop' / 'labs' / 'final' / 'final.py'}",
                                          "--seeds", "1", "--duration", "20", "--cpu-limit", "5", "--start-timeout",
                                          "40", "--out", str(out)])
    assert r.returncode == 0, r.stderr[-3000:]
    assert "[tournament 1/2]" in r.stderr and "left" in r.stderr   # the progress display
    return out, r.json()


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
