"""Fault points (pickbus.faults) and arming them (pickbus.testing.faults): a point fires only as
often as it is armed, in process, and a misspelt point is refused with the valid names. Armed
from the environment of a real child process: tests/bus/test_faults.py."""

from __future__ import annotations

import pytest

from pickbus import faults
from pickbus.errors import ConfigError
from pickbus.testing.faults import armed, catalogue, fault_env

POINT = faults.point("testsuite.flaky", "fires for the tests of this module only")


def test_unarmed_point_never_fires() -> None:
    with armed():
        assert not any(POINT.fire() for _ in range(5))


def test_armed_point_fires_as_often_as_armed(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(faults.ENV, raising=False)
    with armed("testsuite.flaky"):
        assert [POINT.fire() for _ in range(3)] == [True, False, False]
    with armed("testsuite.flaky:2", "testsuite.flaky"):
        assert [POINT.fire() for _ in range(4)] == [True, True, True, False]
    with armed("testsuite.flaky:always"):
        assert all(POINT.fire() for _ in range(10))
    assert not POINT.fire()  # disarmed again after the block


def test_declaring_twice_gives_the_same_point_and_it_is_catalogued() -> None:
    assert faults.point("testsuite.flaky", "again") is POINT
    assert catalogue()["testsuite.flaky"] == "fires for the tests of this module only"


def test_bad_specs_and_names_are_refused() -> None:
    with pytest.raises(ConfigError, match="positive integer or 'always'"):
        fault_env("testsuite.flaky:0")
    with pytest.raises(ConfigError, match="<owner>.<what>"):
        faults.point("nodot", "no owner")
    with armed("testsuite.flaky", "testsuite.flakey", "other.x"):
        with pytest.raises(ConfigError, match=r"unknown fault point\(s\) testsuite.flakey; valid: testsuite.flaky"):
            faults.check("testsuite.")
        faults.check("strategy.")  # other owners' names are theirs to check
