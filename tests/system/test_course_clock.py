"""A course script's time on the bus clock (``pickbus course run``, :mod:`pickbus.course.clock`).

- In lockstep (the default) a script that sleeps with ``time.sleep`` sleeps bus time: ``time.time``,
  ``time.monotonic``, ``time.perf_counter``, ``monotonic_ns`` and ``rospy.get_time`` all advance by
  exactly the sleep, ``time.time`` is the fixed epoch plus sim time (held at it before ENTER), its
  computing costs no sim time (main thread and a thread it started: both hold the barrier), and an
  ``Event`` / ``Queue`` timeout and ``rospy.sleep`` are bus seconds too; a busy wait on
  ``time.time()`` or ``time_in_seconds()`` steps through sim time. The state read before
  ENTER (past the barrier: nothing is released before the start) is the held world's;
  ``on_state_callback`` is called through the match.
- ``--wall-time-calls`` (the host with ``PICKBUS_COURSE_TIME=wall``) leaves the real functions; it
  implies ``--clock realtime`` and is refused with ``--clock lockstep`` (tests/unit/test_course_clock.py).

Every check is on the script's own readings (sim time is a function of the match), never on how
long the machine took.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pickbus.course.clock import EPOCH_S
from pickbus.course.host import TIME_ENV
from pickbus.testing.match_runner import run_course

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tests" / "course_clock" / "labs" / "final" / "final.py"
SLEEP_S = 3.0
#: a bus-time wait ends at the first sim step at or after its deadline (2 ms steps)
STEP = 0.005


def test_course_script_sleeps_on_the_bus_clock(tmp_path: Path) -> None:
    logs, out = tmp_path / "logs", tmp_path / "clock.json"
    p, script_log = run_course(SCRIPT, ["--seed", "1", "--duration", "8", "--param", f"out={out}", "--param", "arm=true",
                                        "--param", f"sleep={SLEEP_S}"], logs, tmp_path)
    assert p.returncode == 0, f"{p.stderr[-3000:]}\n--- script:\n{script_log[-3000:]}"
    r = p.json()
    assert r["clock"] == "lockstep" and r["time_calls"] == "bus", r
    assert isinstance(r["script_exit"], dict) and r["script_exit"]["exit_code"] == 0, r
    assert "warning" not in r   # the script saw the course's world whatever the machine's speed
    got = json.loads(out.read_text())
    msg = f"{got}\n--- script:\n{script_log[-2000:]}"
    assert got["sleep_is_builtin"] is False, msg
    # before ENTER the world is held at time 0: the script's clock reads the epoch, its arm the held state
    assert got["pre"] == EPOCH_S and len(got["q_before_enter"]) == 7, msg
    assert EPOCH_S <= got["t0"] < EPOCH_S + 6.0, msg   # sim time from the epoch, not the machine's date
    for k in ("slept_time", "slept_monotonic", "slept_perf", "slept_rospy"):
        assert got[k] == pytest.approx(SLEEP_S, abs=STEP), (k, msg)
    assert got["slept_ns"] == pytest.approx(SLEEP_S * 1e9, abs=STEP * 1e9), msg
    # computing (the main thread, and a thread the script started) costs no sim time: both hold the clock
    assert got["main_compute"] == 0.0 and got["worker_compute"] == 0.0, msg
    assert got["worker_slept"] == pytest.approx(0.5, abs=STEP), msg
    assert got["event_set"] is True and got["event_waited"] == pytest.approx(0.5, abs=2 * STEP), msg
    assert got["event_timed_out"] is True and got["event_timeout"] == pytest.approx(0.25, abs=STEP), msg
    assert got["queue_timeout"] == pytest.approx(0.2, abs=STEP), msg
    assert got["rospy_slept"] == pytest.approx(0.25, abs=STEP), msg
    # a busy wait on the clock steps through sim time (a spin's reads wait a step), not for ever
    assert got["spun_time"] == pytest.approx(0.3, abs=STEP) and got["spun_utils"] == pytest.approx(0.2, abs=STEP), msg
    # on_state_callback (100 Hz of bus time) runs on a registered thread, through the sleeps
    assert got["state_callbacks"] > 100 and got["last_callback_s"] >= SLEEP_S, msg


def test_wall_time_calls_leave_the_real_clock(tmp_path: Path) -> None:
    """The host with the real time functions (what --wall-time-calls gives the script): no bus needed."""
    out = tmp_path / "wall.json"
    env = dict(os.environ, PICKBUS_COURSE_PARAMS=json.dumps({"team": "blue", "out": str(out), "bus": False,
                                                              "sleep": 0.2}))
    env[TIME_ENV] = "wall"
    before = time.time()
    p = subprocess.run([sys.executable, "-m", "pickbus.course.host", str(SCRIPT)], capture_output=True, text=True,
                       timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    got = json.loads(out.read_text())
    assert got["sleep_is_builtin"] is True, got
    assert got["pre"] >= before and got["t0"] >= got["pre"], got   # the machine's clock, not the epoch
    assert got["slept_time"] >= 0.2 and got["main_compute"] > 0.0, got   # wall time passes while it computes
