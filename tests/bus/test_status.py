"""`pickbus status` and the dependency watch against a real router process and real services.

A kinematics process told by its launcher that it was restarted twice (as ``pickbus up`` does,
through PICKBUS_RESTARTS / PICKBUS_LAST_EXIT) is listed with its host, pid, version, uptime, state,
restarts and last error; the router is listed like a service; a gripper with no robot on the bus
reports DEGRADED with the reason (and `pickbus health` says 1 with it); the dependency watch
follows real liveliness tokens coming and going, alternatives included.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from typing import Any, Iterator

import pytest

from pickbus import __version__
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.deps import Dependencies
from pickbus.bus.node import Node
from pickbus.testing.match_runner import CliRun, MatchRunner
from pickbus.testing.procs import Proc, proc_env, start_proc

CLI = [sys.executable, "-m", "pickbus.cli.main"]
LAST_EXIT = "killed by SIGKILL at 2026-01-01T00:00:00Z"


@pytest.fixture(scope="module")
def stack() -> Iterator[tuple[BusConfig, dict[str, Proc]]]:
    """A router, a kinematics process on its third run and a gripper without a robot, in their own cell."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = BusConfig(cell="statustest", connect=(endpoint,))
    procs = {"router": start_proc("router", [*CLI, "router", "--listen", endpoint, "--cell", bus.cell])}
    env = proc_env(bus)
    procs["kinematics"] = start_proc("kinematics", [*CLI, "kinematics"], {
        **env, "PICKBUS_RESTARTS": "2", "PICKBUS_LAST_EXIT": LAST_EXIT})
    procs["gripper"] = start_proc("gripper", [*CLI, "gripper"], env)
    try:
        yield bus, procs
    finally:
        for p in reversed(list(procs.values())):
            p.stop()


def _status(bus: BusConfig, *args: str) -> CliRun:
    return MatchRunner(proc_env(bus), timeout_s=120.0).run(["status", *args])


def _rows_when(bus: BusConfig, ready: Any, wall_s: float = 120.0) -> dict[str, dict[str, Any]]:
    """`pickbus status --json` until ``ready(rows)`` holds (services take a few s to start)."""
    end = time.monotonic() + wall_s
    while True:
        r = _status(bus, "--json")
        assert r.returncode == 0, r.stderr
        doc = r.json()
        assert doc["cell"] == bus.cell
        rows = {row["name"]: row for row in doc["services"]}
        if ready(rows) or time.monotonic() > end:
            return rows


def test_status_lists_every_live_service(stack: tuple[BusConfig, dict[str, Proc]]) -> None:
    bus, procs = stack
    # (from its second status on, a rate covers a whole period with a status in it)
    rows = _rows_when(bus, lambda rows: {"router", "kinematics", "gripper"} <= rows.keys()
                      and all(rows[n]["state"] != "-" for n in ("router", "kinematics", "gripper"))
                      and rows["kinematics"]["uptime_s"] > 3.0)
    assert {"router", "kinematics", "gripper"} <= rows.keys(), (rows, procs["kinematics"].log()[-2000:])
    kin = rows["kinematics"]
    assert kin["state"] == "RUNNING", kin
    assert (kin["host"], kin["pid"], kin["version"]) == (socket.gethostname(), procs["kinematics"].popen.pid,
                                                        __version__), kin
    assert kin["uptime_s"] > 0 and kin["cell"] == bus.cell
    assert kin["restarts"] == 2 and kin["last_error"] == LAST_EXIT, kin
    assert kin["dropped"] == 0 and kin["decode_errors"] == 0
    assert kin["rate_out_hz"] > 0, kin  # at least its own status, once a second
    router = rows["router"]
    assert router["state"] == "RUNNING" and router["phase"] == "routing", router
    assert router["pid"] == procs["router"].popen.pid and router["restarts"] == 0
    # the table: a header and one line per service, with the reason of any state that is not RUNNING
    text = _status(bus).stdout.splitlines()
    assert text[0].split()[:4] == ["NAME", "CELL", "HOST", "PID"], text
    line = next(t for t in text if t.startswith("kinematics "))
    assert str(procs["kinematics"].popen.pid) in line.split() and "RUNNING" in line.split(), line


def test_a_service_without_its_dependency_is_degraded(stack: tuple[BusConfig, dict[str, Proc]]) -> None:
    bus, procs = stack
    rows = _rows_when(bus, lambda rows: rows.get("gripper", {}).get("state") not in (None, "-"))
    grip = rows["gripper"]
    assert grip["state"] == "DEGRADED", (grip, procs["gripper"].log()[-2000:])
    assert grip["state_reason"] == "needs sim|gateway (not seen)", grip
    assert procs["gripper"].alive(), "a missing dependency is no reason to exit"
    r = subprocess.run([*CLI, "health", "gripper", "--timeout", "3"], env=proc_env(bus), capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 1, r.stdout
    assert r.stdout.strip() == "gripper: alive but DEGRADED (phase -): needs sim|gateway (not seen)", r.stdout


def _until(pred: Any, wall_s: float = 20.0) -> bool:
    end = time.monotonic() + wall_s
    while not pred():
        if time.monotonic() > end:
            return False
        time.sleep(0.02)
    return True


def test_dependencies_follow_liveliness_tokens(stack: tuple[BusConfig, dict[str, Proc]]) -> None:
    """Real tokens: two nodes the watcher needs (one of them as an alternative) come and go."""
    bus, _ = stack
    changes: list[list[str]] = []
    with Node("dep-watcher", bus, clock=False) as watcher:
        deps = Dependencies(watcher, ["kinematics", "dep-a", "dep-x|dep-b"], changes.append)
        try:
            assert _until(lambda: deps.missing() == ["dep-a", "dep-x|dep-b"]), deps.missing()
            assert deps.reason() == "needs dep-a (not seen), dep-x|dep-b (not seen)"
            a = Node("dep-a", bus, clock=False)
            with Node("dep-b", bus, clock=False):
                assert _until(lambda: deps.missing() == []), deps.missing()
                assert deps.reason() == ""
                a.close()
                assert _until(lambda: deps.missing() == ["dep-a"]), deps.missing()
                assert deps.reason().startswith("needs dep-a (gone ") and deps.reason().endswith(" s ago)")
            assert _until(lambda: deps.missing() == ["dep-a", "dep-x|dep-b"]), deps.missing()
            # on_change runs on the Zenoh thread after missing() has changed: wait for its last call
            assert _until(lambda: changes[-1] == ["dep-a", "dep-x|dep-b"]) and [] in changes, changes
            assert watcher.counters.get("dependency_lost") >= 2
        finally:
            deps.close()
