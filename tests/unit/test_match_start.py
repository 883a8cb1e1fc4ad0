"""``pickbus match-start``'s phase at a time: waiting before the start, running, ended after the
duration. The process on a wall-clock cell: tests/bus/test_match_start.py."""

from __future__ import annotations

from pickbus.cli.match_start import phase_at


def test_phase_at() -> None:
    assert phase_at(5, 10, 1.0) == "waiting" and phase_at(10, 10, 1e-9) == "running"
    assert phase_at(10 + 10**9, 10, 1.0) == "ended"
