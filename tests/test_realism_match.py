"""A short match under ``--realism typical`` (webcam-like camera, noisy robot readings, varied blocks,
drifting turntable): the strategy still stacks the four static blocks and the referee counts them all
(none still touching the robot at the end)."""

from __future__ import annotations

import json
import subprocess
import sys


def test_short_match_under_typical_realism_stacks_the_static_blocks() -> None:
    cmd = [sys.executable, "-m", "pickbus.cli.main", "match", "--seed", "2", "--strategy", "static",
           "--duration", "90", "--realism", "typical", "--perturb", "--json", "--wall-timeout", "1500"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=1600)
    lines = [ln for ln in p.stdout.strip().splitlines() if ln.startswith("{")]
    assert lines, f"no JSON result (rc {p.returncode}):\n{p.stderr[-3000:]}"
    res = json.loads(lines[-1])
    assert res.get("realism") == "typical", res
    assert res["static_stacked"] == 4, (res, p.stderr[-3000:])
    assert res["excluded"] == [] and res["toppled"] == 0, res
