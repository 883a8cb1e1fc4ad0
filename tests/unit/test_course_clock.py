"""``pickbus course run``'s clock options: lockstep by default; ``--wall-time-calls`` implies
``--clock realtime`` and is refused with ``--clock lockstep``. A course script's time on the bus
clock: tests/system/test_course_clock.py."""

from __future__ import annotations

import argparse
from typing import Callable

import pytest

from pickbus.cli import course as course_cli
from pickbus.course import clock as course_clock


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


def _in_module(module: str, call: Callable[[], bool]) -> Callable[[], bool]:
    """A function whose frame belongs to ``module`` (its globals' ``__name__``) that returns ``call()``."""
    namespace: dict[str, object] = {"__name__": module, "call": call}
    exec("def relay():\n    return call()\n", namespace)
    relay = namespace["relay"]
    if not callable(relay):
        raise TypeError("relay")
    return relay


def _condition_wait() -> bool:
    """Stands for the patched ``Condition.wait``: asks whose wait this is."""
    return course_clock._wall_waiter()


def test_a_condition_wait_is_a_bus_wait_only_when_the_script_makes_it() -> None:
    # the script's own Event.wait / Queue.get: threading's (and queue's) frames, then the script's
    by_script = _in_module("__main__", _in_module("queue", _in_module("threading", _condition_wait)))
    assert by_script() is False
    # zenoh-python's Thread.start of a query's callback thread, from pickbus on the script thread:
    # threading's Event.wait, this module's Thread.start wrapper, then pickbus.bus.node
    by_pickbus = _in_module("pickbus.bus.node", _in_module(course_clock.__name__,
                                                            _in_module("threading", _condition_wait)))
    assert by_pickbus() is True
    assert _in_module("zenoh.ext", _in_module("threading", _condition_wait))() is True
    # a library the script uses is the script's (its waits are the script's bus waits)
    assert _in_module("scipy.optimize", _in_module("threading", _condition_wait))() is False
