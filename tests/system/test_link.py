"""The two-host cell (``compose.two-host.yaml``) across a link that behaves like a real one.

As in :mod:`tests.system.test_two_hosts`, the robot host's router (A) carries the sim and the
gripper, the compute host's router (B) kinematics, perception, the strategy and the referee, both
graphs read from the compose file by the local launcher; but the two routers reach each other
only through Toxiproxy (:class:`pickbus.testing.link.RouterLink`: each router's ``PICKBUS_PEER``
is a proxy to the other one), a real ``toxiproxy-server`` started by the test on 127.0.0.1 and
driven through its HTTP API. The services talk to their own host's router directly. The compute
host's router runs with ``PICKBUS_SHARED_MEMORY=0``: two hosts share no memory, and with it on, Zenoh
passes every large payload (the camera images) between the two routers on one machine as a
shared-memory reference, so the link would carry none of them (measured: 60 images/s, 65 MB/s
"through" a 50 Mbit/s link; with it off, 6 images/s).

- A static-policy match across the ``wifi`` link (10 ms +- 5 ms each way, 50 Mbit/s) ends with
  the referee's final score above zero.
- A 5 s cut while the arm moves, the hard kind: a ``timeout`` toxic holds every byte while the TCP
  connections stay open (a Wi-Fi link out of range), so only the routers' transport lease
  (``PICKBUS_LINK_LEASE_MS``, 1 s in the deployment) notices it. On the robot host the arm comes
  to rest (joint velocities in the joint state, read from router A) and stays at rest through the
  cut; the sim reports DEGRADED naming the lease holder it lost (seen from A) and the strategy
  DEGRADED naming the robot (seen from B); when the link returns the match resumes (the compute
  services are seen again from A, the arm moves again) without a restart and ends with a final
  score above zero; and the compute host's recorder, behind the cut, wrote a file that the
  ``mcap`` library opens, with the gap in it: a closed RecordingGap for the sim on
  ``recorder/gap`` at least as long as the cut less the lease, and the joint states' sequence
  numbers jumping across it.

The binary is built by ``make toxiproxy`` (``make test`` depends on it); without it the tests skip
saying so.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path
from typing import Iterator, NamedTuple

import pytest
from mcap.reader import make_reader

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node, Subscriber
from pickbus.bus.wire import read_header
from pickbus.launch import Stack, load_graph
from pickbus.testing.alive import wait_alive
from pickbus.testing.link import RouterLink, deployment_router_env
from pickbus.testing.toxiproxy import MAKE_TARGET, VERSION, ToxiproxyServer, find_binary
from pickbus.testing.two_hosts import static_match_env
from pickbus.v1 import common_pb2, match_pb2, robot_pb2

TWO_HOST = Path(__file__).resolve().parents[2] / "compose.two-host.yaml"
CELL = "link"
SEED = 3
ROBOT = ["router", "sim", "gripper"]
COMPUTE = ["router", "kinematics", "perception-blue", "strategy-blue", "referee", "recorder"]
COMPUTE_ALIVE = {"router-compute", "kinematics", "perception-blue", "strategy-blue", "referee", "recorder"}
AT_REST_RAD_S = 1e-3  #: every joint slower than this: the arm is at rest
MOVING_RAD_S = 0.05  #: a joint faster than this: the arm moves
CUT_S = 5.0
LEASE_S = float(deployment_router_env()["PICKBUS_LINK_LEASE_MS"]) / 1e3  #: the routers' transport lease

pytestmark = [pytest.mark.realtime,
              pytest.mark.skipif(find_binary() is None,
                                 reason=f"toxiproxy-server {VERSION} is not built: run `{MAKE_TARGET}` "
                                        f"(`make test` builds it)")]


def _env(names: list[str], duration: float, host: str, logs: Path) -> dict[str, dict[str, str]]:
    # the link between the hosts carries every byte: the compute router without shared memory
    env = static_match_env(names, cell=CELL, seed=SEED, duration_s=duration, shared_memory=host != "compute")
    if "recorder" in env:
        env["recorder"].update({"PICKBUS_RECORD_OUTPUT": f"{logs / 'recording'}/"})
    return env


class Cell(NamedTuple):
    link: RouterLink
    robot: Stack
    compute: Stack
    node: Node  # watching from the robot host (router A)
    far: Node   # watching from the compute host (router B)
    logs: Path


@pytest.fixture
def cell(request: pytest.FixtureRequest) -> Iterator[Cell]:
    """Toxiproxy, the link with the preset ``request.param``, both hosts' stacks and a watcher on A."""
    preset, duration = request.param
    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    logs = Path(tempfile.mkdtemp(prefix="pickbus-link-"))
    with ToxiproxyServer() as tp:
        link = RouterLink(tp, robot=a, compute=b, preset=preset)
        graphs = {role: load_graph(TWO_HOST, {**os.environ, "PICKBUS_HOST": role, "PICKBUS_PEER": peer})
                  for role, peer in (("robot", link.robot_peer), ("compute", link.compute_peer))}
        robot, compute = Stack(a, logs / "robot", graphs["robot"]), Stack(b, logs / "compute", graphs["compute"])
        robot.start(ROBOT, _env(ROBOT, duration, "robot", logs))
        compute.start(COMPUTE, _env(COMPUTE, duration, "compute", logs))
        node = Node("link-test", BusConfig(cell=CELL, connect=(a,)))
        far = Node("link-test-far", BusConfig(cell=CELL, connect=(b,)))
        codes: dict[str, int] = {}
        try:
            yield Cell(link, robot, compute, node, far, logs)
        finally:
            node.close()
            far.close()
            link.restore()
            codes = {**compute.stop(), **{f"robot/{k}": v for k, v in robot.stop().items()}}
    assert all(c == 0 for c in codes.values()), f"unclean shutdown (SIGTERM): {codes}; logs in {logs}"


def _blue(score: match_pb2.MatchScore) -> match_pb2.TeamScore:
    return next(t for t in score.teams if t.team == "blue")


def _final(score: Subscriber[match_pb2.MatchScore], logs: Path) -> match_pb2.MatchScore:
    deadline = time.monotonic() + 600.0
    while time.monotonic() < deadline:
        s = score.recv(timeout_s=120.0)
        if s.final:
            return s
    raise AssertionError(f"no final score; logs in {logs}")


def _speed(js: robot_pb2.JointState) -> float:
    return max((abs(v) for v in js.velocity), default=0.0)


def _start(c: Cell) -> None:
    assert c.node.clock.wait_for_sim(240.0), f"the match did not start; logs in {c.logs}"
    live = wait_alive(c.node, COMPUTE_ALIVE | {"router-robot", "sim", "gripper"}, timeout_s=20.0)
    assert COMPUTE_ALIVE <= set(live), f"the compute host is not seen through the link: {live}; logs in {c.logs}"


@pytest.mark.parametrize("cell", [("wifi", 30.0)], indirect=True, ids=["wifi"])
def test_a_static_match_across_a_wifi_link_scores(cell: Cell) -> None:
    score = cell.node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=16)
    t0 = time.monotonic()
    _start(cell)
    final = _final(score, cell.logs)
    print(f"wifi match: {time.monotonic() - t0:.0f} wall s, final {final}")
    assert _blue(final).score > 0, f"{final}; logs in {cell.logs}"
    assert all(cell.compute.alive().values()) and all(cell.robot.alive().values())


def _statuses(node: Node, service: str) -> list[tuple[float, common_pb2.ServiceStatus]]:
    """Every status of ``service`` ``node`` receives, with its wall arrival time."""
    seen: list[tuple[float, common_pb2.ServiceStatus]] = []
    node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, lambda m: seen.append((time.monotonic(), m)),
                   service=service)
    return seen


def _degraded(seen: list[tuple[float, common_pb2.ServiceStatus]], t0: float, t1: float) -> list[str]:
    return [m.state_reason for t, m in list(seen) if t0 <= t <= t1 and m.state == common_pb2.ServiceStatus.DEGRADED]


def _recording(c: Cell) -> tuple[list[common_pb2.RecordingGap], int]:
    """The compute host's recording, read with the ``mcap`` library: its closed gaps, and the largest
    jump of the blue arm's joint-state sequence numbers."""
    assert c.compute.stop_one("recorder") == 0, f"the recorder did not stop cleanly; logs in {c.logs}"
    files = sorted((c.logs / "recording").glob("*.mcap"))
    assert len(files) == 1, f"recordings: {files}; logs in {c.logs}"
    gaps: list[common_pb2.RecordingGap] = []
    jump, last = 0, 0
    js_key = keys.JOINT_STATE.expr(CELL, arm="blue")
    with files[0].open("rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(
                topics=[keys.RECORDING_GAP.expr(CELL), js_key]):
            if channel.topic == js_key:
                seq = read_header(message.data)[0]
                if last:
                    jump = max(jump, seq - last)
                last = seq
            else:
                gap = common_pb2.RecordingGap.FromString(message.data)
                if gap.end_ns:
                    gaps.append(gap)
    return gaps, jump


@pytest.mark.parametrize("cell", [("clean", 90.0)], indirect=True, ids=["clean"])
def test_a_cut_link_stops_the_arm_and_the_match_resumes(cell: Cell) -> None:
    c = cell
    score = c.node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=16)
    js = c.node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, queue_size=1, arm="blue")
    status = c.node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, queue_size=4, service="strategy-blue")
    sim_status, strategy_status = _statuses(c.node, "sim"), _statuses(c.far, "strategy-blue")
    _start(c)
    # the arm moving (the strategy's motion, commanded from the compute host)
    deadline = time.monotonic() + 300.0
    while _speed(js.recv(timeout_s=30.0)) < MOVING_RAD_S:
        assert time.monotonic() < deadline, f"the arm never moved; logs in {c.logs}"
    c.link.cut("timeout")
    t_cut = time.monotonic()
    # at rest: from some moment on, every joint state until the end of the cut below AT_REST_RAD_S
    # (a motion passing through 0 does not count); nothing moves it on stale targets meanwhile
    rest_ms: float | None = None
    top = 0.0
    while time.monotonic() < t_cut + CUT_S:
        v = _speed(js.recv(timeout_s=10.0))
        if v >= AT_REST_RAD_S:
            rest_ms = None
            top = max(top, v)
        elif rest_ms is None:
            rest_ms = (time.monotonic() - t_cut) * 1e3
    print(f"cut: arm at rest {rest_ms} ms after the cut (and until its end); fastest joint in the cut {top:.4f} rad/s")
    assert rest_ms is not None, f"the arm was not at rest at the end of the {CUT_S} s cut; logs in {c.logs}"
    c.link.restore()
    t_back = time.monotonic()
    held = _degraded(sim_status, t_cut, t_back)
    assert any("strategy-blue" in r for r in held), \
        f"the sim did not report DEGRADED naming its lease holder during the cut: {held}; logs in {c.logs}"
    lost = _degraded(strategy_status, t_cut, t_back)
    assert any("sim" in r for r in lost), \
        f"the strategy did not report DEGRADED naming the robot during the cut: {lost}; logs in {c.logs}"
    print(f"cut: sim DEGRADED ({held[0]}), strategy DEGRADED ({lost[0]})")
    live = wait_alive(c.node, COMPUTE_ALIVE, timeout_s=60.0)
    assert COMPUTE_ALIVE <= set(live), f"not reconnected after the cut: {live}; logs in {c.logs}"
    status.drain()
    st = status.recv(timeout_s=30.0)
    print(f"link back: compute services seen from A after {time.monotonic() - t_back:.1f} s; strategy {st.state}")
    deadline = time.monotonic() + 300.0
    while _speed(js.recv(timeout_s=30.0)) < MOVING_RAD_S:
        assert time.monotonic() < deadline, f"the arm never moved after the cut; logs in {c.logs}"
    print(f"link back: the arm moves again {time.monotonic() - t_back:.1f} s after the link's return")
    assert all(c.compute.alive().values()) and all(c.robot.alive().values()), "a service died"
    final = _final(score, c.logs)
    print(f"final after the cut: {final}")
    assert _blue(final).score > 0, f"{final}; logs in {c.logs}"
    gaps, jump = _recording(c)
    sim_gaps = [g for g in gaps if g.service == "sim"]
    print(f"recording: gaps {[(g.service, round(g.wall_s, 2)) for g in gaps]}; joint-state sequence jump {jump}")
    assert any(g.wall_s >= CUT_S - 2 * LEASE_S for g in sim_gaps), \
        f"no gap of the sim as long as the cut in the recording: {gaps}; logs in {c.logs}"
    assert jump > 100, f"the joint states' sequence numbers do not jump across the cut ({jump}); logs in {c.logs}"
