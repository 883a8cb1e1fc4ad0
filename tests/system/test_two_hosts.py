"""A cell across two hosts (``compose.two-host.yaml``), here two routers on two loopback ports.

The robot host's router (A) carries the sim and the gripper; the compute host's router (B) carries
kinematics, perception, the strategy and the referee; the two routers are meshed by
``PICKBUS_ROUTER_PEERS`` (each names the other), and every service talks only to its own host's
router. Both hosts' graphs come from the compose file through the local launcher, with
``PICKBUS_HOST`` / ``PICKBUS_PEER`` as a real host would set them.

A static-policy match plays across the routers; once the first block is on the stack (and the
strategy has let go of it), router B is killed (SIGKILL): the compute services' tokens vanish on
A's side. B is restarted on its port, its services reconnect by themselves (their liveliness tokens
and status come back through A), and the match still ends with the referee's final score above
zero.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Mapping

import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.errors import ConfigError
from pickbus.launch import Stack, load_graph
from pickbus.testing.alive import AliveWatch
from pickbus.testing.two_hosts import static_match_env
from pickbus.v1 import common_pb2, match_pb2

TWO_HOST = Path(__file__).resolve().parents[2] / "compose.two-host.yaml"
CELL = "twohosts"
SEED = 3
DURATION = 50.0  # sim s: the first static block is on the stack at about 20 s
ROBOT = ["router", "sim", "gripper"]
COMPUTE = ["router", "kinematics", "perception-blue", "strategy-blue", "referee"]
COMPUTE_ALIVE = {"router-compute", "kinematics", "perception-blue", "strategy-blue", "referee"}


def _host(role: str, own: str, peer: str, logs: Path) -> Stack:
    """One host's stack: the two-host compose graph as that host would read it."""
    graph = load_graph(TWO_HOST, {**os.environ, "PICKBUS_HOST": role, "PICKBUS_PEER": peer})
    return Stack(own, logs / role, graph)


def _env(names: list[str]) -> dict[str, dict[str, str]]:
    return static_match_env(names, cell=CELL, seed=SEED, duration_s=DURATION)


def _kill(stack: Stack, name: str) -> None:
    """SIGKILL one service of a stack (a crash, not a clean stop) and forget it."""
    run = next(r for r in stack.running if r.svc.name == name)
    run.popen.kill()
    run.popen.wait()
    stack.running.remove(run)


def _blue(score: match_pb2.MatchScore) -> match_pb2.TeamScore:
    return next(t for t in score.teams if t.team == "blue")


@pytest.mark.realtime  # a realtime two-host match, leases and heartbeats in wall time
def test_a_match_across_two_meshed_routers_survives_a_router_restart() -> None:
    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    logs = Path(tempfile.mkdtemp(prefix="pickbus-two-hosts-"))
    robot, compute = _host("robot", a, b, logs), _host("compute", b, a, logs)
    envs: Mapping[str, dict[str, str]] = _env(COMPUTE)
    robot.start(ROBOT, _env(ROBOT))
    compute.start(COMPUTE, envs)
    node = Node("two-hosts-test", BusConfig(cell=CELL, connect=(a,)))  # watching from the robot host
    try:
        watch = AliveWatch(node)  # one watch throughout: it sees the tokens come, go and come back
        score = node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=16)
        status = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, queue_size=4, service="strategy-blue")
        assert node.clock.wait_for_sim(180.0), f"the match did not start; logs in {logs}"
        before = watch.wait(COMPUTE_ALIVE | {"router-robot", "sim", "gripper"}, timeout_s=10.0)
        assert COMPUTE_ALIVE <= set(before), before
        # play until the first block is on the stack and the strategy has let go of it
        deadline = time.monotonic() + 300.0
        done = 0
        while done < 1 and time.monotonic() < deadline:
            c = {k.name: k.value for k in status.recv(timeout_s=30.0).counters}
            done = c.get("placed", 0) + c.get("calibrated", 0)
        first = score.wait_latest(10.0)
        assert done >= 1 and _blue(first).score > 0 and not first.final, f"no block stacked; logs in {logs}"

        _kill(compute, "router")
        gone = watch.wait(COMPUTE_ALIVE, present=False, timeout_s=15.0)
        assert not (COMPUTE_ALIVE & set(gone)), f"the compute services are still seen from A: {gone}"
        compute.start(["router"], envs)
        back = watch.wait(COMPUTE_ALIVE, timeout_s=60.0)
        assert COMPUTE_ALIVE <= set(back), f"not reconnected: {back}; logs in {logs}"
        assert all(compute.alive().values()), f"a compute service died: {compute.alive()}; logs in {logs}"
        status.drain()
        assert status.recv(timeout_s=20.0).service == "strategy-blue"  # its status crosses the mesh again

        final = None
        deadline = time.monotonic() + 300.0
        while final is None and time.monotonic() < deadline:
            s = score.recv(timeout_s=60.0)
            final = s if s.final else None
        assert final is not None, f"no final score; logs in {logs}"
        assert _blue(final).score > 0 and final.match_time_s >= DURATION - 0.1, final
    finally:
        node.close()
        codes = {**compute.stop(), **{f"robot/{k}": v for k, v in robot.stop().items()}}
    assert all(c == 0 for c in codes.values()), f"unclean shutdown (SIGTERM): {codes}; logs in {logs}"


COMPOSE_BIN = shutil.which("docker-compose")


@pytest.mark.skipif(COMPOSE_BIN is None, reason="docker-compose is not installed (`make test` installs it)")
@pytest.mark.parametrize("profile", ["robot", "real", "compute"])
def test_the_two_host_file_is_valid_compose_and_needs_its_host_and_peer(profile: str) -> None:
    assert COMPOSE_BIN is not None
    argv = [COMPOSE_BIN, "-f", TWO_HOST.name, "--profile", profile, "config", "-q"]
    env = {**os.environ, "PICKBUS_HOST": profile, "PICKBUS_PEER": "tcp/192.0.2.7:7447"}
    ok = subprocess.run(argv, cwd=TWO_HOST.parent, env=env, capture_output=True, text=True, timeout=60)
    assert ok.returncode == 0, ok.stderr
    env.pop("PICKBUS_PEER")
    bad = subprocess.run(argv, cwd=TWO_HOST.parent, env=env, capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "PICKBUS_PEER" in bad.stderr, bad.stderr
    with pytest.raises(ConfigError, match="PICKBUS_PEER"):  # the local launcher refuses it the same way
        load_graph(TWO_HOST, env)
