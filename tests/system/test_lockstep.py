"""Lockstep time: a match is a function of its seed (the same events and the same commands at the
same sim times, with CPU burners beside it or not); a silent participant is dropped after the
grace and the match still ends with a score; real hardware refuses lockstep."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from pickbus.testing.burners import burners
from pickbus.testing.match_runner import last_json, run_match

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

STATIC_12S = ["--seed", "1", "--strategy", "static", "--duration", "12", "--clock", "lockstep"]


def _events(r: dict[str, Any]) -> list[tuple[str, str, str, float]]:
    return [(e["team"], e["kind"], e["block"], e["t"]) for e in r["events"]]


@pytest.fixture(scope="module")
def quiet_run() -> dict[str, Any]:
    return run_match(STATIC_12S)


def test_lockstep_match_runs_and_hashes_its_commands(quiet_run: dict[str, Any]) -> None:
    assert quiet_run["_rc"] == 0, quiet_run["_stderr"]
    assert quiet_run["clock"] == "lockstep"
    assert quiet_run["commands"] >= 5, "the static strategy moved the arm and the gripper"
    assert len(quiet_run["command_hash"]) == 64
    assert quiet_run["lockstep"]["releases"] > 0


def test_the_same_seed_plays_the_same_match_beside_cpu_burners(quiet_run: dict[str, Any]) -> None:
    with burners(2):
        loaded = run_match(STATIC_12S)
    assert loaded["_rc"] == 0, loaded["_stderr"]
    assert loaded["command_hash"] == quiet_run["command_hash"], "every command at the same sim time"
    assert loaded["commands"] == quiet_run["commands"]
    assert _events(loaded) == _events(quiet_run)
    assert loaded["score"] == quiet_run["score"]


def _children(pid: int) -> dict[str, int]:
    """{service command word: pid} of the processes whose parent is ``pid``."""
    out: dict[str, int] = {}
    for p in Path("/proc").iterdir():
        if not p.name.isdigit():
            continue
        try:
            ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            argv = (p / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        if ppid == pid and b"pickbus.cli.main" in argv:
            i = argv.index(b"pickbus.cli.main")
            if i + 1 < len(argv):
                out[argv[i + 1].decode()] = int(p.name)
    return out


def test_a_silent_participant_is_dropped_after_the_grace_and_the_match_ends() -> None:
    logs = Path(tempfile.mkdtemp(prefix="pickbus-lockstep-drop-"))
    argv = [sys.executable, "-m", "pickbus.cli.main", "match", "--seed", "1", "--strategy", "static",
            "--duration", "15", "--lockstep-grace", "2", "--logs", str(logs), "--wall-timeout", "1200", "--json"]
    match = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    stopped: list[int] = []

    def freeze_perception() -> None:
        sim_log = logs / "sim-match.log"
        end = time.monotonic() + 600
        while time.monotonic() < end and match.poll() is None:  # until sim time runs
            if sim_log.is_file() and "every participant joined" in sim_log.read_text(errors="replace"):
                break
            time.sleep(0.5)
        # at once: the 15 s match plays in about 3 s of wall time (a 3 s wait found it over)
        pid = _children(match.pid).get("perception")
        if pid is not None:
            os.kill(pid, signal.SIGSTOP)
            stopped.append(pid)
            time.sleep(6.0)  # three graces of silence
            os.kill(pid, signal.SIGCONT)

    t = threading.Thread(target=freeze_perception, daemon=True)
    t.start()
    out, err = match.communicate(timeout=1300)
    t.join(timeout=30)
    assert stopped, "perception was found and frozen"
    result = last_json(out)
    assert result is not None and "score" in result, err[-2000:]
    sim_log = (logs / "sim-match.log").read_text(errors="replace")
    assert "participant dropped from the barrier" in sim_log and '"participant": "perception-blue"' in sim_log
    assert "silent" in sim_log, "dropped for its silence, not its token"
    assert result["lockstep"]["dropped"].get("perception-blue", 0) >= 1


def test_a_real_gateway_refuses_lockstep() -> None:
    env = dict(os.environ, PICKBUS_CLOCK="lockstep")
    p = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "gateway", "--robot-ip", "127.0.0.1"],
                       env=env, capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    assert "refuses PICKBUS_CLOCK=lockstep" in (p.stderr + p.stdout)


def _decisions(lines: list[str]) -> list[int]:
    """Sim ns of the commands in a PICKBUS_COMMAND_LOG that are decisions (stops are not charged)."""
    out = []
    for ln in lines:
        t, _arm, kind, *_ = ln.split(" ", 4)
        if kind == "StopCommand" or (kind == "GripperCommand" and "mode: STOP" in ln):
            continue
        out.append(int(t))
    return out


def test_a_fixed_compute_cost_delays_every_decision_and_keeps_the_match_deterministic(
        quiet_run: dict[str, Any], tmp_path: Path) -> None:
    cost = 0.25
    runs = []
    for i in range(2):
        log = tmp_path / f"commands-{i}.log"
        r = run_match(STATIC_12S + ["--compute-cost", f"fixed:{cost}"],
                      env={**os.environ, "PICKBUS_COMMAND_LOG": str(log)})
        assert r["_rc"] == 0, r["_stderr"]
        runs.append((r, _decisions(log.read_text().splitlines())))
    (a, ta), (b, tb) = runs
    assert a["compute_cost"] == f"fixed:{cost}"
    assert a["command_hash"] == b["command_hash"] and ta == tb, "a fixed cost is deterministic"
    assert a["command_hash"] != quiet_run["command_hash"], "the charged decisions went out later"
    assert len(ta) >= 3
    gaps = [(y - x) * 1e-9 for x, y in zip(ta, ta[1:])]
    assert min(gaps) >= cost - 0.002, f"a decision {min(gaps):.3f} s after the previous one, under {cost} s"
