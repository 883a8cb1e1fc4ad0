"""A toppled stack is noticed from perception and rebuilt: one short match on the real stack.

``pickbus match`` (seed 3, static policy, 140 sim s; every service its own process, real physics
and cameras) with the fault point ``strategy.knock_top`` armed: at the third placement the hand
makes the toppling move on purpose (the horizontal move at the release height across the pads,
the move that toppled the 10-high stacks). The strategy must notice it from the camera within 2 s
of sim time, log the transition MEASURE_TOP -> REBUILD with the reason, pick fallen blocks back
onto the stack, and the referee (ground truth) must score a stack at least 3 high again.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import pytest

from pickbus.testing.faults import fault_env
from pickbus.testing.match_runner import run_match

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

DURATION = 140.0  # room for the rebuild to retry: one fallen pick may fail (a block lying against the platform)


def _records(path: Path) -> list[dict[str, object]]:
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return out


def test_knocked_stack_is_noticed_within_2_s_and_rebuilt() -> None:
    logs = Path(tempfile.mkdtemp(prefix="pickbus-topple-test-"))
    env = {**os.environ, **fault_env("strategy.knock_top")}
    result = run_match(["--seed", "3", "--strategy", "static", "--duration", str(DURATION), "--speed", "max",
                        "--logs", str(logs)], env=env, timeout_s=1500)
    assert result["_rc"] == 0, f"match failed: {result['_stderr'][-2000:]}; logs in {logs}"
    recs = _records(logs / "strategy-blue.log")
    knocked = [r for r in recs if r.get("event") == "knocked"]
    assert len(knocked) == 1, f"the fault point did not fire once; logs in {logs}"
    t_knock = float(knocked[0]["t"])  # type: ignore[arg-type]
    topple = [r for r in recs if r.get("event") == "transition" and r.get("src") == "MEASURE_TOP"
              and r.get("dst") == "REBUILD"]
    assert topple, f"no MEASURE_TOP -> REBUILD transition; logs in {logs}"
    assert str(topple[0]["why"]).startswith("stack toppled: 3 believed")
    dt = float(topple[0]["t"]) - t_knock  # type: ignore[arg-type]
    assert 0.0 <= dt < 2.0, f"topple noticed {dt:.2f} s after the knock"
    back = [r for r in recs if r.get("event") == "transition" and r.get("src") == "PICK_FALLEN" and r.get("dst") == "PLACE"]
    assert back, f"no fallen block picked back; logs in {logs}"
    # the referee (ground truth): a stack at least 3 high again (10 x (25 + 76 + 127) mm = 2,286 points)
    assert result["score"] >= 2280, f"the stack was not rebuilt: {result}; logs in {logs}"
