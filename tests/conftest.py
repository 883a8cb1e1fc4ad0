"""Shared fixtures: a real router process on a free port, bus configs, and one plain match under
typical realism that two test files read (process helpers are in :mod:`pickbus.testing.procs`)."""

from __future__ import annotations

import os
import sys
from typing import Iterator

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from pickbus.bus.config import BusConfig, free_port  # noqa: E402
from pickbus.testing.match_runner import MatchRun, run_match  # noqa: E402
from pickbus.testing.procs import plain_env, start_proc  # noqa: E402
from pickbus.testing.security import wait_port  # noqa: E402


@pytest.fixture(scope="module")
def router() -> Iterator[str]:
    """A `pickbus router` process on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start_proc("router", [sys.executable, "-m", "pickbus.cli.main", "router", "--listen", endpoint])
    wait_port(endpoint)  # listening 0.1 s after the start (it slept 0.5 s)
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


# -- the parallel passes (`make test`: pytest -n N --dist loadgroup --no-loadscope-reorder) ------------
#: files that share a session fixture, so one worker plays it once for both (typical_static_match)
_SHARED = {"test_realism_match.py": "typical_static_match", "test_security.py": "typical_static_match"}
_TIER_ORDER = {"system": 0, "bus": 1, "unit": 2}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Under xdist (``-n``), a file is one unit of work (its module fixtures are set up once), and the
    units are handed out longest first: the files marked ``slow`` (a file-level ``pytestmark``, or one
    test of it), then the system tier, the bus tier and the unit tier, so the short ones fill the end
    of the pass. xdist keeps this order only under ``--no-loadscope-reorder`` (by default it hands out
    the files with the most tests first, unit files of 30 fast tests ahead of a 100 s match).
    (The workers collect: xdist gives each a ``workerinput``; a plain run is left as it is.)"""
    if not hasattr(config, "workerinput"):
        return
    group = {item.nodeid: _SHARED.get(item.path.name, item.nodeid.split("::")[0]) for item in items}
    slow = {group[item.nodeid] for item in items if item.get_closest_marker("slow") is not None}
    for item in items:
        item.add_marker(pytest.mark.xdist_group(group[item.nodeid]))
    items.sort(key=lambda it: (group[it.nodeid] not in slow, _TIER_ORDER.get(it.path.parent.name, 3)))
