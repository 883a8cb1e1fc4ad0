"""A short match under ``--realism typical`` (webcam-like camera, noisy robot readings, varied blocks,
drifting turntable): the strategy still stacks the four static blocks and the referee counts them all
(none still touching the robot at the end). The match is the session's ``typical_static_match``
(tests/conftest.py), which tests/system/test_security.py compares its secure run with."""

from __future__ import annotations

from pickbus.testing.match_runner import MatchRun


def test_short_match_under_typical_realism_stacks_the_static_blocks(typical_static_match: MatchRun) -> None:
    res = typical_static_match.result
    assert "error" not in res, res
    assert res.get("realism") == "typical", res
    assert res["static_stacked"] == 4, res
    assert res["excluded"] == [] and res["toppled"] == 0, res
