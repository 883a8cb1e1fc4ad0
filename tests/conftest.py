"""Shared fixtures: a real router process on a free port, bus configs, and one plain match under
typical realism that two test files read (process helpers are in :mod:`pickbus.testing.procs`)."""

from __future__ import annotations

import os
import sys
import time
from typing import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from pickbus.bus.config import BusConfig, free_port  # noqa: E402
from pickbus.testing.match_runner import MatchRun, run_match  # noqa: E402
from pickbus.testing.procs import plain_env, start_proc  # noqa: E402


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    """A `pickbus router` process on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_proc("router", [sys.executable, "-m", "pickbus.cli.main", "router", "--listen", endpoint])
    time.sleep(0.5)
    yield endpoint
    proc.stop()


@pytest.fixture()
def cell(request: pytest.FixtureRequest) -> str:
    """A cell name unique to the test, so tests sharing a router never see each other's data."""
    return "t" + str(abs(hash(request.node.nodeid)) % 10**8)


@pytest.fixture()
def bus(router: str, cell: str) -> BusConfig:
    return BusConfig(cell=cell, connect=(router,))


@pytest.fixture(scope="session")
def typical_static_match() -> MatchRun:
    """One 90 s static match on seed 2 under ``--realism typical --perturb``, plain (no secure profile).

    Read by tests/system/test_realism_match.py (the static blocks are stacked under realism) and by
    tests/system/test_security.py (the same match under ``secure`` scores as this one): one match, not two.
    90 s: the fourth static block was on the stack at 61-63 s of sim time in every run of session 6's
    typical-realism bench, so the score does not hang on where the end falls in a placement."""
    args = ["--seed", "2", "--strategy", "static", "--duration", "90", "--realism", "typical", "--perturb"]
    return MatchRun(args, run_match(args, env=plain_env()))
