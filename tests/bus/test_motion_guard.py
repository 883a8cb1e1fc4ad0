"""Guarded moves of the strategy's Motion against the real sim: a blocked descent stops.

The sim runs as its own process; :class:`Motion` (local IK, the bridge's trajectory channel, joint
state with external torques and the tracked reference) is driven from this one. Near the edge of
the workspace the force estimated from joint torques can miss a contact (a tall stack was pressed
with 77 N), so a guarded move also stops when the TCP lags its reference: this test switches the
force check off and expects the lag check alone to stop a descent onto the goal platform, and no
false stop in free air. The stop is the bridge's (the trajectory's ``ContactGuard``, checked every
control period), not one the client saw at its next poll: a guarded placement must not depend on
how often the client reads the joint state.
"""

from __future__ import annotations

import sys
import threading
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.kin.poses import top_down_pose
from services.strategy.arm_port import BusArmPort
from services.strategy.geometry import TeamGeometry
from services.strategy.motion import Motion, lag_threshold
from pickbus.v1 import common_pb2
from pickbus.world.config import load_world
from pickbus.testing.procs import proc_env, start_proc

WORLD = load_world()
TEAM = "blue"
NO_FORCE = 0.0  # N: the force check off, so only the lag check can stop the move


@pytest.fixture(scope="module")
def motion(router: str) -> Iterator[Motion]:
    bus = BusConfig(cell="guardtest", connect=(router,))
    sim = start_proc("sim-guard", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "2",
                                   "--teams", TEAM], env=proc_env(bus))
    node = Node("guard-test", bus)
    try:
        port = BusArmPort(node, TEAM, WORLD, stop=threading.Event())
        port.arm.state(timeout_s=60.0)  # joint state is live (a sim starts slowly on a loaded machine)
        yield Motion(port, WORLD)
    finally:
        node.close()
        assert sim.stop() == 0


def test_a_blocked_descent_stops_on_tracking_lag(motion: Motion) -> None:
    geo = TeamGeometry.from_world(WORLD, TEAM)
    x, y, top = (float(v) for v in geo.goal_xyz)
    motion.pose(top_down_pose(x, y, top + 0.10, 0.0))
    # free air: 4 cm down at guard speed, no false stop
    free = motion.guarded_line(top_down_pose(x, y, top + 0.06, 0.0), max_speed=0.03, threshold_n=NO_FORCE,
                               lag_m=lag_threshold(0.03))
    assert not free.contact, f"stopped in free air (lag {free.lag_m * 1e3:.1f} mm)"
    # onto the platform and 3 cm into it: the fingertips are blocked at the surface
    g = motion.guarded_line(top_down_pose(x, y, top - 0.03, 0.0), max_speed=0.03, threshold_n=NO_FORCE,
                            lag_m=lag_threshold(0.03))
    assert g.contact and g.by == "lag"
    node = motion.port.node if isinstance(motion.port, BusArmPort) else None
    assert node is not None
    status = node.subscribe(keys.ROBOT_STATUS, common_pb2.ServiceStatus, queue_size=1, arm=TEAM)
    # the sim runs in wall time (speed 2, a 1 Hz status): beside CPU burners its status can be seconds late
    try:
        braked = status.wait_latest(30.0, lambda s: any(c.name == "guard_stop_lag" for c in s.counters))
    except BusTimeout:
        last = status.latest()
        raise AssertionError("the bridge's guard did not count a lag stop; its last status counters: "
                             f"{ {c.name: c.value for c in last.counters} if last else None }") from None
    assert {c.name: c.value for c in braked.counters}["guard_stop_lag"] == 1   # the bridge braked, once
    z = float(g.T_tcp[2, 3])
    assert top - 0.008 < z < top + 0.02, f"stopped at {z - top:+.4f} m from the platform top"
    assert np.all(np.isfinite(motion.q()))
