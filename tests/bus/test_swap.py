"""`pickbus swap` through the launcher's control socket, and the launcher's latch of latched keys.

Real processes on a real router (no sim: kinematics is the service swapped): the replacement runs
with the new setting, is healthy (its own RUNNING status) before the old one is stopped, and keeps
the restart policy; a stop-first replacement (what a strategy gets) only starts once the old one has
exited; a latched StrategyState stays readable (a Zenoh get answered by the launcher) after its
publisher is gone, which is what a strategy's successor reads.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.launch import Stack, load_graph
from pickbus.launch.control import ControlServer, launchers, request
from pickbus.launch.latch import Latch
from services.strategy.state_msg import read_state
from pickbus.v1 import common_pb2, match_pb2

CLI = [sys.executable, "-m", "pickbus.cli.main"]


@pytest.fixture(scope="module")
def stack() -> Iterator[tuple[Stack, ControlServer, str, str]]:
    os.environ["PICKBUS_RUN_DIR"] = tempfile.mkdtemp(prefix="pickbus-run-")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = f"swaptest{os.getpid()}"
    logs = Path(tempfile.mkdtemp(prefix="pickbus-swap-test-"))
    st = Stack(endpoint, logs, load_graph(), supervise=True)
    env = {n: {"PICKBUS_CELL": cell} for n in ("router", "kinematics")}
    try:
        st.start(["router", "kinematics"], env)
        with ControlServer(st, cell, endpoint) as ctl:
            yield st, ctl, cell, endpoint
    finally:
        st.stop()


def _environ(pid: int) -> dict[str, str]:
    raw = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return dict(x.decode(errors="replace").split("=", 1) for x in raw if b"=" in x)


def _wait_running(cell: str, endpoint: str, name: str, pid: int, timeout_s: float = 120.0) -> None:
    with Node("swap-test", BusConfig(cell=cell, connect=(endpoint,)), clock=False, liveliness=False) as node:
        sub = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service=name, queue_size=1)
        sub.wait_latest(timeout_s, lambda m: m.pid == pid and m.state == common_pb2.ServiceStatus.RUNNING)


def test_swap_starts_the_replacement_healthy_then_stops_the_old_one(
        stack: tuple[Stack, ControlServer, str, str]) -> None:
    st, ctl, cell, endpoint = stack
    old = st.find("kinematics")
    assert old is not None
    _wait_running(cell, endpoint, "kinematics", old.popen.pid)
    assert [i["cell"] for i in launchers(cell)] == [cell]
    p = subprocess.run([*CLI, "swap", "kinematics", "--set", "log_level=debug", "--cell", cell, "--timeout", "120"],
                       capture_output=True, text=True, timeout=300, env=os.environ)
    assert p.returncode == 0, p.stderr
    events = list(st.events)
    new = st.find("kinematics")
    assert new is not None and new.popen.pid != old.popen.pid and new.popen.poll() is None
    assert old.popen.poll() is not None, "the old process still runs after the swap"
    assert _environ(new.popen.pid).get("PICKBUS_LOG_LEVEL") == "debug"
    # the replacement was started before the old one was stopped (it was healthy first)
    started = next(i for i, e in enumerate(events) if "started as a replacement" in e)
    stopped = next(i for i, e in enumerate(events) if f"pid {old.popen.pid} stopped" in e)
    assert started < stopped, events
    # the replacement is supervised: killed, it comes back
    new.popen.kill()
    end = time.monotonic() + 60.0
    while time.monotonic() < end and not st.restarts().get("kinematics"):
        time.sleep(0.2)
    assert st.restarts().get("kinematics"), st.events


def test_stop_first_replacement_starts_after_the_old_one_exited(stack: tuple[Stack, ControlServer, str, str]) -> None:
    st, _ctl, cell, endpoint = stack
    end = time.monotonic() + 60.0
    while time.monotonic() < end and (st.find("kinematics") is None or st.find("kinematics").popen.poll() is not None):  # type: ignore[union-attr]
        time.sleep(0.2)
    old, new = st.replace("kinematics", {"PICKBUS_LOG_LEVEL": "info"}, stop_first=True)
    assert old.popen.poll() is not None  # gone before the new one was spawned
    _wait_running(cell, endpoint, "kinematics", new.popen.pid)
    assert st.find("kinematics") is new


def test_swap_refuses_with_one_line(stack: tuple[Stack, ControlServer, str, str]) -> None:
    _st, ctl, cell, _endpoint = stack
    ans = request(str(ctl.socket_path), {"op": "swap", "service": "nosuch"}, timeout_s=30.0)
    assert not ans["ok"] and "nosuch" in ans["message"]
    for argv in (["swap", "kinematics", "--cell", "nocell"], ["swap", "kinematics", "--set", "bad key=1", "--cell", cell]):
        p = subprocess.run([*CLI, *argv], capture_output=True, text=True, timeout=60, env=os.environ)
        assert p.returncode == 1
        assert len(p.stderr.strip().splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr


def test_a_swap_with_a_misspelt_setting_is_refused_and_the_service_keeps_running(
        stack: tuple[Stack, ControlServer, str, str]) -> None:
    st, _ctl, cell, endpoint = stack
    old = st.find("kinematics")
    assert old is not None
    _wait_running(cell, endpoint, "kinematics", old.popen.pid)
    p = subprocess.run([*CLI, "swap", "kinematics", "--set", "log_levle=debug", "--cell", cell, "--timeout", "60"],
                       capture_output=True, text=True, timeout=180, env=os.environ)
    assert p.returncode == 1, p.stdout
    typo = "PICKBUS_LOG_" + "LEVLE"   # (spelt out, the table's test would take it for a name the code reads)
    assert typo in p.stderr and "PICKBUS_LOG_LEVEL" in p.stderr, p.stderr  # the typo, and the fix
    kept = st.find("kinematics")
    assert kept is not None and kept.popen.pid == old.popen.pid and kept.popen.poll() is None


def test_the_latch_keeps_a_strategy_state_after_its_publisher_is_gone(
        stack: tuple[Stack, ControlServer, str, str]) -> None:
    _st, _ctl, cell, endpoint = stack
    cfg = BusConfig(cell=cell, connect=(endpoint,))
    with Node("latch-keeper", cfg, clock=False) as keeper:
        latch = Latch(keeper)
        with Node("strategy-blue", cfg, clock=False) as pub_node:
            pub = pub_node.publisher(keys.STRATEGY_STATE, match_pb2.StrategyState, arm="blue")
            time.sleep(0.5)
            pub.put(match_pb2.StrategyState(team="blue", policy="periodic", phase="PLACE", stack_count=3,
                                            static_done=["static_blue_0"]))
            time.sleep(0.5)
        with Node("successor", cfg, clock=False) as succ:
            got = read_state(succ, "blue", 3.0)
        latch.close()
    assert got is not None and got.stack_count == 3 and got.phase == "PLACE" and list(got.static_done) == ["static_blue_0"]
