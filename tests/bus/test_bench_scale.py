"""``pickbus bench scale`` and its synthetic cell (:mod:`pickbus.testing.synthetic_cell`).

The synthetic cell answers commands through the real bridge arm channel: a target inside the limits
is accepted and the kinematic arm's joint state goes there, one outside is refused with its code.
The bench, run short on 1 and 2 cells through one router and two meshed routers, gives a row per
topology and cell count in which round trips were answered, images and joint states delivered.
Behaviour only: no timing is asserted.
"""

from __future__ import annotations

import threading
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.testing.match_runner import MatchRunner
from pickbus.testing.synthetic_cell import SyntheticCell
from pickbus.v1 import robot_pb2
from pickbus.world.config import load_world

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)


@pytest.fixture()
def synthetic(bus: BusConfig) -> Iterator[SyntheticCell]:
    with Node("bridge-synthetic", bus, clock=False) as node:
        cell = SyntheticCell(node, ("red", "blue"), camera_hz=5.0)
        t = threading.Thread(target=cell.run, daemon=True)
        t.start()
        yield cell
        cell.stop.set()
        t.join(timeout=10.0)


def test_synthetic_cell_answers_through_the_arm_channel(bus: BusConfig, synthetic: SyntheticCell) -> None:
    world = load_world()
    q0 = np.asarray(world.panda.neutral, float)
    goal = q0 + np.array([0.1, -0.05, 0.0, 0.05, 0.0, 0.0, 0.0])
    bad = q0.copy()
    bad[0] = world.panda.joint_upper[0] + 0.5
    with Node("client-synthetic", bus, clock=False) as node:
        results = node.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, arm="blue", queue_size=16)
        states = node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, arm="blue", queue_size=1)
        states.wait_latest(30.0)
        pub = node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm="blue")
        pub.put(robot_pb2.JointTarget(command_id=7, position=bad.tolist()))
        refused = results.wait_latest(30.0, lambda r: r.command_id == 7)
        assert not refused.accepted and refused.code == robot_pb2.POSITION_LIMIT
        pub.put(robot_pb2.JointTarget(command_id=8, position=goal.tolist(), velocity_scale=1.0))
        assert results.wait_latest(30.0, lambda r: r.command_id == 8).accepted
        there = states.wait_latest(60.0, lambda s: bool(np.allclose(s.position, goal, atol=1e-3)))
        assert len(there.name) == 7 and there.header.frame_id == "blue/panda_link0"
    assert synthetic.images > 0


def test_bench_scale_rows() -> None:
    out = MatchRunner(timeout_s=400.0).run(["bench", "scale", "--json", "--counts", "1,2", "--measure-s", "2",
                                            "--warmup-s", "1", "--rate", "20"])
    assert out.returncode == 0, out.stderr[-2000:]
    res = out.json()
    assert res["cell_kind"] == "synthetic"
    assert {"cells", "rtt_p99_ratio_4_vs_1", "rtt_p99_ratio_4_vs_1_two_routers", "goal_met"} <= set(res)
    rows = {(r["topology"], r["cells"]): r for r in res["cells"]}
    assert set(rows) == {(t, n) for t in ("one_router", "two_routers") for n in (1, 2)}
    for r in rows.values():
        assert r["rtt_samples"] > 0 and r["rtt_p99_ms"] >= r["rtt_p50_ms"] > 0
        assert r["images_delivered_per_s"] > 0 and r["images_published_per_s"] > 0
        assert r["joint_states_delivered_per_s"] > 0
        assert r["router_cpu_per_cell_pct"] >= 0
