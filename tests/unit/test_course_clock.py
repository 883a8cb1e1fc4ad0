"""``pickbus course run``'s clock options: lockstep by default; ``--wall-time-calls`` implies
``--clock realtime`` and is refused with ``--clock lockstep``. A course script's time on the bus
clock: tests/system/test_course_clock.py."""

from __future__ import annotations

import argparse

import pytest

from pickbus.cli import course as course_cli


def _run_args(*extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    course_cli.add_arguments(parser)
    return parser.parse_args(["run", "final.py", *extra])


def test_clock_defaults_and_wall_time_calls() -> None:
    assert course_cli.clock_mode(_run_args()) == "lockstep"
    assert course_cli.clock_mode(_run_args("--clock", "realtime")) == "realtime"
    assert course_cli.clock_mode(_run_args("--wall-time-calls")) == "realtime"
    with pytest.raises(SystemExit, match="--wall-time-calls needs --clock realtime"):
        course_cli.clock_mode(_run_args("--clock", "lockstep", "--wall-time-calls"))
