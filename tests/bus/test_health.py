"""`pickbus health` against a real router process and real service processes: 0 for a live,
RUNNING service, 1 for a missing or stopped one, each with its one-line reason; the router has its
own liveliness token and status, so it is probed (and listed) like the others."""

from __future__ import annotations

import subprocess
import sys
import time
from typing import Iterator

import pytest

from pickbus.bus.config import BusConfig, free_port
from pickbus.testing.procs import Proc, proc_env, start_proc

CLI = [sys.executable, "-m", "pickbus.cli.main"]


@pytest.fixture(scope="module")
def cell_bus() -> Iterator[BusConfig]:
    """A router alive in its own cell."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = BusConfig(cell="healthtest", connect=(endpoint,))
    router = start_proc("router", [*CLI, "router", "--listen", endpoint, "--cell", bus.cell])
    try:
        yield bus
    finally:
        router.stop()


def _health(bus: BusConfig, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, "health", *args], env=proc_env(bus), capture_output=True, text=True, timeout=120)


def _healthy_within(bus: BusConfig, name: str, proc: Proc, wall_s: float) -> subprocess.CompletedProcess[str]:
    """Probe until it says 0 (a service takes a few seconds to start) or ``wall_s`` pass."""
    end = time.monotonic() + wall_s
    while True:
        r = _health(bus, name, "--timeout", "5")
        if r.returncode == 0 or time.monotonic() > end or not proc.alive():
            return r


def test_a_live_service_is_healthy(cell_bus: BusConfig) -> None:
    kin = start_proc("kinematics-probe", [*CLI, "kinematics", "--name", "kinematics-probe"], proc_env(cell_bus))
    try:
        r = _healthy_within(cell_bus, "kinematics-probe", kin, 90.0)
        assert r.returncode == 0, (r.stdout, r.stderr, kin.log()[-2000:])
        assert r.stdout.startswith("kinematics-probe: alive and RUNNING"), r.stdout
    finally:
        assert kin.stop() == 0, kin.log()[-2000:]
    # once it is gone, the same probe says 1 and why
    r = _health(cell_bus, "kinematics-probe", "--timeout", "3")
    assert r.returncode == 1, r.stdout
    assert "no liveliness token" in r.stdout, r.stdout


def test_a_missing_service_is_not(cell_bus: BusConfig) -> None:
    r = _health(cell_bus, "strategy-blue", "--timeout", "2")
    assert r.returncode == 1, r.stdout
    assert r.stdout.strip() == "strategy-blue: no liveliness token in cell 'healthtest' within 2 s", r.stdout


def test_the_router_is_probed_and_listed_like_a_service(cell_bus: BusConfig) -> None:
    r = _health(cell_bus, "router", "--timeout", "5")
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert r.stdout.startswith("router: alive and RUNNING (phase routing"), r.stdout
    listed = subprocess.run([*CLI, "services"], env=proc_env(cell_bus), capture_output=True, text=True, timeout=60)
    assert "router" in listed.stdout.split(), listed.stdout


def test_the_service_name_defaults_to_pickbus_name(cell_bus: BusConfig) -> None:
    """The image's HEALTHCHECK runs `pickbus health` bare: the container's PICKBUS_NAME is the service."""
    # as in the router's own container, whose environment also says where the router listens
    env = {**proc_env(cell_bus), "PICKBUS_NAME": "router", "PICKBUS_LISTEN": cell_bus.connect[0]}
    r = subprocess.run([*CLI, "health", "--timeout", "5"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout
    env.pop("PICKBUS_LISTEN")
    env.pop("PICKBUS_NAME")
    r = subprocess.run([*CLI, "health"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "name a service" in r.stdout, r.stdout


def test_without_a_router_the_probe_says_so() -> None:
    bus = BusConfig(cell="healthtest", connect=(f"tcp/127.0.0.1:{free_port()}",))  # nobody listens there
    r = _health(bus, "router", "--timeout", "2")
    assert r.returncode == 1, r.stdout
    assert r.stdout.startswith("router: bus unreachable ("), r.stdout
