"""The strategy service: short matches on the real stack (every service its own process, real
physics and cameras). Its pure parts (detection fusion, camera correction, disk model, hand pose,
seeds): tests/unit/test_strategy.py.

* ``test_short_match_...``: a static-policy match (seed 3, 100 sim s) with the first grasp aimed
  wrong on purpose (fault point ``strategy.grasp_high``, armed through ``pickbus.testing.faults``):
  the strategy retries it from a fresh observation, stacks the four static blocks, and the
  referee's final score equals the score the test computes from truth.
  Strategy, perception and kinematics are separate processes with their own liveliness tokens.
* ``test_strategy_never_subscribes_to_truth``: the same cell without the referee (and without
  this test listening to truth): while the strategy plays, no subscriber anywhere on the bus
  matches ``pickbus/<cell>/sim/truth`` (zenoh matching status of a probe publisher), so neither the
  strategy nor perception reads ground truth.
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.launch import Stack, load_graph
from services.referee.scoring import BlockPose, score_stack
from pickbus.testing.faults import fault_env
from pickbus.v1 import common_pb2, match_pb2, perception_pb2, sim_pb2
from pickbus.world.config import load_world

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

WORLD = load_world()


# ----------------------------------------------------------------------------- on the real stack

SEED = 3
DURATION = 100.0  # the 4th static block lands near 61 s sim; margin for a loaded machine (speed max)


def _start(cell: str, with_referee: bool, faults: tuple[str, ...] = ()) -> tuple[Stack, Node, Path]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    logs = Path(tempfile.mkdtemp(prefix="pickbus-strategy-test-"))
    st = Stack(endpoint, logs, load_graph())
    players = ["kinematics", "gripper", "perception-blue", "strategy-blue"] + (["referee"] if with_referee else [])
    names = ["router", "sim", *players]
    env = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": "blue", "PICKBUS_DURATION": str(DURATION),
               "PICKBUS_CLOCK": "lockstep",  # lockstep: the match is a function of its seed
               # the barrier waits for the players started here (compose's list has the referee)
               "PICKBUS_LOCKSTEP_PARTICIPANTS": ",".join(p.replace("-blue", "-{arm}") for p in players
                                                         if p != "kinematics")} for n in names}
    env["sim"].update({"PICKBUS_SEED": str(SEED), "PICKBUS_SPEED": "max", "PICKBUS_WAIT_FOR": ",".join(players),
                       "PICKBUS_SIM_DURATION": str(DURATION + 5.0)})
    env["strategy-blue"].update({"PICKBUS_POLICY": "static", **(fault_env(*faults) if faults else {})})
    st.start(names, env)
    node = Node("strategy-test", BusConfig(cell=cell, connect=(endpoint,)))
    return st, node, logs


def _counters(msg: common_pb2.ServiceStatus) -> dict[str, int]:
    return {c.name: c.value for c in msg.counters}


@pytest.fixture(scope="module")
def short_match() -> Iterator[dict[str, object]]:
    cell = "strategytest"
    st, node, logs = _start(cell, with_referee=True, faults=("strategy.grasp_high", "strategy.held_low"))
    out: dict[str, object] = {"logs": logs}
    try:
        score = node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=8)
        truth = node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=1)
        status = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus,
                                queue_size=1, service="strategy-blue")
        assert node.clock.wait_for_sim(120.0), (logs / "sim.log").read_text()[-2000:]
        deadline = time.monotonic() + 1500.0  # a guard only: under lockstep the load changes no outcome
        final = None
        live: list[str] = []
        pids: dict[str, int] = {}
        while time.monotonic() < deadline:
            if not live and node.clock.now() > 5.0:
                live = node.live_services()
                pids = {r.svc.name: r.popen.pid for r in st.running if r.popen.poll() is None}
            try:
                s = score.recv(timeout_s=1.0)
            except Exception:
                assert all(st.alive().get(n, True) for n in ("strategy-blue", "perception-blue", "kinematics")), \
                    f"a service died; logs in {logs}"
                continue
            if s.final:
                final = s
                break
        assert final is not None, f"no final score; logs in {logs}"
        node.clock.sleep(0.5, wall_timeout_s=5.0)
        out.update(final=final, truth=truth.wait_latest(10.0), status=status.wait_latest(10.0), live=live, pids=pids)
        yield out
    finally:
        node.close()
        codes = st.stop()
    assert all(c == 0 for c in codes.values()), f"unclean shutdown (SIGTERM): {codes}; logs in {logs}"


def test_short_match_stacks_the_static_blocks_and_the_score_matches_truth(short_match: dict[str, object]) -> None:
    final = short_match["final"]
    truth = short_match["truth"]
    assert isinstance(final, match_pb2.MatchScore) and isinstance(truth, sim_pb2.SimTruth)
    blue = next(t for t in final.teams if t.team == "blue")
    assert blue.static_stacked == 4, f"{blue}; logs in {short_match['logs']}"
    # the test's own score from ground truth, with the referee's scoring rules
    goal = next(f for f in truth.fixtures if f.name == "blue/goal")
    poses = [BlockPose(b.block_id, WORLD.match.dynamic_value if b.kind == perception_pb2.DYNAMIC
                       else WORLD.match.static_value, matrix_from_pose(b.pose)) for b in truth.blocks]
    centre = np.array([goal.pose.position.x, goal.pose.position.y, goal.pose.position.z])
    mine = score_stack(poses, centre, (goal.size.x, goal.size.y), WORLD.blocks.edge)
    assert len(mine) == 4
    assert abs(sum(s.points for s in mine) - blue.score) <= 0.005 * blue.score + 1.0, (mine, blue.score)
    # four blocks of 50.8 mm stand straight: about 25 + 76 + 127 + 178 mm, times 10 points
    assert 3900 < blue.score < 4200


def test_failed_grasp_is_retried_from_a_fresh_observation(short_match: dict[str, object]) -> None:
    status = short_match["status"]
    assert isinstance(status, common_pb2.ServiceStatus)
    c = _counters(status)
    assert c.get("grasp_failed", 0) >= 1 and c.get("grasp_retries", 0) >= 1, c
    assert c.get("state_spot_static", 0) >= 5, c  # 4 blocks + at least one fresh look for the retry
    assert c.get("grasp_ok", 0) >= 4 and c.get("placed", 0) + c.get("calibrated", 0) >= 4, c


def _transitions(logs: Path) -> list[dict[str, object]]:
    out = []
    for line in (logs / "strategy-blue.log").read_text().splitlines():
        try:
            d = json.loads(line)
        except ValueError:
            continue
        if d.get("event") in ("transition", "escalate"):
            out.append(d)
    return out


def test_a_blocked_placement_escalates_instead_of_a_third_identical_try(short_match: dict[str, object]) -> None:
    """Fault point strategy.held_low (issue 28's failing place): the first placement believes its
    block 3 cm higher in the hand, so the plain approach presses it onto the stack top. After two
    identical failures the next try is another approach, and the block still ends on the stack."""
    logs = short_match["logs"]
    assert isinstance(logs, Path)
    ev = _transitions(logs)
    fails = [str(d["why"]) for d in ev if d.get("src") == "PLACE" and d.get("dst") == "RECOVER"]
    assert not any("[failure 3 of plan" in w for w in fails), fails
    direct = [w for w in fails if "'direct')]" in w]  # NOT_ARRIVED: the block pressed on the stack top
    assert len(direct) == 2 and "[failure 2 of plan" in direct[1], fails
    assert any(d.get("event") == "escalate" for d in ev), ev[-5:]
    placed = [str(d["why"]) for d in ev if d.get("src") == "PLACE" and d.get("dst") == "MEASURE_TOP"]
    assert any(", guarded)" in w or ", regrasped)" in w for w in placed), placed
    c = _counters(short_match["status"])  # type: ignore[arg-type]
    assert c.get("placed", 0) + c.get("calibrated", 0) >= 4, c


def test_strategy_perception_kinematics_are_separate_processes(short_match: dict[str, object]) -> None:
    live = short_match["live"]
    pids = short_match["pids"]
    assert isinstance(live, list) and isinstance(pids, dict)
    for name in ("strategy-blue", "perception-blue", "kinematics", "gripper", "sim", "referee"):
        assert name in live, live
    trio = [pids[n] for n in ("strategy-blue", "perception-blue", "kinematics")]
    assert len(set(trio)) == 3, pids


def test_strategy_never_subscribes_to_truth() -> None:
    cell = "strategynotruth"
    st, node, logs = _start(cell, with_referee=False)
    try:
        assert node.clock.wait_for_sim(120.0), (logs / "sim.log").read_text()[-2000:]
        probe = node.publisher(keys.SIM_TRUTH, sim_pb2.SimTruth)  # never puts: only asks who matches
        status = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus,
                                queue_size=1, service="strategy-blue")
        # the probe itself is seen by a subscriber of our own: the check works
        canary = node.session.declare_subscriber(keys.key("sim_truth", cell), lambda s: None)
        t_end = time.monotonic() + 10.0
        while not probe.has_subscribers() and time.monotonic() < t_end:
            time.sleep(0.1)
        assert probe.has_subscribers(), "matching status does not work across the router"
        canary.undeclare()
        time.sleep(1.0)
        seen = 0
        t_end = time.monotonic() + 60.0
        placed = 0
        # from start-up through the first grasp: the strategy has subscribed to everything it uses
        while time.monotonic() < t_end and node.clock.now() < 35.0 and placed < 1:
            if probe.has_subscribers():
                seen += 1
            s = status.latest()
            if s is not None:
                placed = max(placed, _counters(s).get("grasp_ok", 0))
            time.sleep(0.2)
        assert seen == 0, "a service subscribes to sim/truth"
        assert placed >= 1, f"the strategy did not get going (grasps {placed}); logs in {logs}"
        probe.undeclare()
    finally:
        node.close()
        codes = st.stop()
    assert all(c == 0 for c in codes.values()), f"unclean shutdown (SIGTERM): {codes}; logs in {logs}"
