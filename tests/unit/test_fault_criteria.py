"""The faults bench's recording criterion: a kill shows in the recorded statuses as a gap or a new pid."""

from __future__ import annotations

from pickbus.testing.fault_injection import fault_visible, restarted_in

S = 1_000_000_000


def _statuses(times_s: list[float], pids: list[int]) -> list[tuple[int, int]]:
    return [(int(t * S), p) for t, p in zip(times_s, pids)]


def test_a_restart_faster_than_the_status_period_is_seen_by_its_new_pid() -> None:
    # statuses every 1 s; killed at 10.2 s, its successor's first status at 11.1 s: no gap over 1.3 s
    samples = _statuses([8, 9, 10, 11.1, 12.1, 13.1], [7, 7, 7, 8, 8, 8])
    seen, gap = fault_visible("kill", samples, 10.2, 11.0)
    assert seen and gap is not None and gap < 1.3
    assert restarted_in(samples, 10.2, 11.0)


def test_a_kill_without_a_new_pid_or_a_gap_is_not_seen() -> None:
    samples = _statuses([8, 9, 10, 11, 12, 13], [7] * 6)
    assert fault_visible("kill", samples, 10.2, 11.0) == (False, 1.0)


def test_a_stop_needs_a_gap_and_a_later_restart_does_not_count() -> None:
    # SIGSTOP for 3 s: a gap; the same pid throughout
    stopped = _statuses([8, 9, 10, 13.2, 14.2], [7] * 5)
    assert fault_visible("stop", stopped, 10.1, 13.1)[0]
    # a new pid long after the window (another fault's restart) is not this fault's
    later = _statuses([8, 9, 10, 11, 12, 20, 21], [7, 7, 7, 7, 7, 9, 9])
    assert not restarted_in(later, 10.2, 11.0)
    assert not fault_visible("stop", _statuses([8, 9, 10, 11, 12], [7, 7, 7, 8, 8]), 10.2, 11.0)[0]
