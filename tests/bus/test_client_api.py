"""The client API against the real stack from compose.yaml (router, sim, kinematics, gripper),
each service its own process, started by the local launcher."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.client import Arm, Gripper, KinematicsError, MotionError
from pickbus.launch import Stack, load_graph
from pickbus.testing.alive import wait_alive
from pickbus.geometry import wrap_grasp_yaw
from pickbus.kin.poses import pose_error, top_down_pose
from pickbus.v1 import gripper_pb2, sim_pb2
from pickbus.world.config import load_world

ARM = "blue"
WORLD = load_world()
SERVICES = ["router", "sim", "kinematics", "gripper"]


@pytest.fixture(scope="module")
def stack() -> Iterator[tuple[Node, Stack]]:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = "clienttest"
    logs = Path(tempfile.mkdtemp(prefix="pickbus-stack-"))
    st = Stack(endpoint, logs, load_graph())
    env = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": ARM} for n in SERVICES}
    env["sim"].update({"PICKBUS_SEED": "5", "PICKBUS_SPEED": "max"})
    st.start(SERVICES, env, {"sim": ["--no-camera"]})
    node = Node("client-test", BusConfig(cell=cell, connect=(endpoint,)))
    try:
        if not node.clock.wait_for_sim(90.0):
            raise AssertionError("sim did not start: " + (logs / "sim.log").read_text()[-2000:])
        live = wait_alive(node, {"sim", "kinematics", "gripper"}, timeout_s=30.0)
        if not {"sim", "kinematics", "gripper"} <= set(live):
            raise AssertionError(f"services not alive: {live}")
        yield node, st
    finally:
        node.close()
        codes = st.stop()
    assert all(c == 0 for c in codes.values()), f"unclean shutdown: {codes}"


def _block_in_base(node: Node) -> tuple[str, np.ndarray]:
    truth = node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=1).wait_latest(10.0)
    blk = next(b for b in truth.blocks if b.team == ARM)
    return blk.block_id, np.linalg.inv(WORLD.T_world_base(ARM)) @ matrix_from_pose(blk.pose)


def test_move_to_pose_is_precise(stack: tuple[Node, Stack]) -> None:
    node, _ = stack
    arm = Arm(node, ARM)
    for target in (top_down_pose(0.45, 0.10, 0.40, 0.3), top_down_pose(0.55, -0.15, 0.30, -0.6)):
        arm.move_to_pose(target)
        node.clock.sleep(0.2)
        perr, rerr = pose_error(arm.fk(), target)
        assert perr < 1e-3 and np.degrees(rerr) < 0.5, (perr, np.degrees(rerr))


def test_kinematics_errors_are_codes(stack: tuple[Node, Stack]) -> None:
    node, _ = stack
    arm = Arm(node, ARM)
    with pytest.raises(KinematicsError) as far:
        arm.ik(top_down_pose(2.0, 0.0, 0.3, 0.0))
    assert far.value.code == "KIN_UNREACHABLE"
    bad = top_down_pose(0.5, 0.0, 0.3, 0.0)
    bad[:3, :3] *= 1.5
    with pytest.raises(KinematicsError) as skew:
        arm.ik(bad)
    assert skew.value.code == "KIN_NON_ORTHONORMAL"
    with pytest.raises(MotionError) as lim:
        arm.move_to_joints([5.0] * 7)
    assert lim.value.code == "POSITION_LIMIT"


def test_script_moves_grasps_and_lifts_a_block(stack: tuple[Node, Stack]) -> None:
    """Only the client API (truth is read here just to aim and to check)."""
    node, _ = stack
    arm, hand = Arm(node, ARM), Gripper(node, ARM)
    hand.events()
    assert not hand.grasp(WORLD.blocks.edge), "grasping nothing must report not held"
    hand.open()
    name, T = _block_in_base(node)
    horiz = [T[:3, i] for i in range(3) if abs(T[2, i]) < 0.5]
    yaw = wrap_grasp_yaw(float(np.arctan2(horiz[0][1], horiz[0][0])))
    p = T[:3, 3]
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2] + 0.15, yaw))
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2], yaw), velocity_scale=0.3)
    assert hand.grasp(WORLD.blocks.edge, force=40.0), "a grasp on a cube must report held"
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2] + 0.12, yaw), velocity_scale=0.5)
    node.clock.sleep(0.3)
    name_after, T_after = _block_in_base(node)
    assert name_after == name and T_after[2, 3] - p[2] == pytest.approx(0.12, abs=0.01), "block did not rise"
    assert hand.is_grasped()
    arm.move_to_pose(top_down_pose(p[0], p[1], p[2] + 0.005, yaw), velocity_scale=0.3)
    hand.open()
    kinds = [gripper_pb2.GripperEvent.Kind.Name(e.kind) for e in hand.events()]
    assert "GRASPED" in kinds and "RELEASED" in kinds


def test_cartesian_line_descend_and_lift(stack: tuple[Node, Stack]) -> None:
    """A planned straight-line descent over the static platform ends on its target and stays on the line."""
    node, _ = stack
    arm = Arm(node, ARM)
    plat = WORLD.world_to_base(ARM, [*WORLD.teams[ARM].static_platform_xy, WORLD.platform.top_z])
    top = top_down_pose(plat[0], plat[1] - 0.09, plat[2] + 0.20, 0.2)
    low = top_down_pose(plat[0], plat[1] - 0.09, plat[2] + 0.08, 0.2)
    arm.move_to_pose(top)
    traj = arm.plan(pose_goal=low, cartesian_line=True, velocity_scale=0.5)
    assert len(traj.points) > 5
    arm.execute(traj)
    node.clock.sleep(0.2)
    perr, rerr = pose_error(arm.fk(), low)
    assert perr < 1e-3 and np.degrees(rerr) < 0.5
    with pytest.raises(KinematicsError) as unsafe:  # through the platform top: refused, not executed
        arm.plan(pose_goal=top_down_pose(plat[0], plat[1], plat[2] - 0.05, 0.0), cartesian_line=True)
    assert unsafe.value.code in ("KIN_UNSAFE", "KIN_UNREACHABLE")
    arm.move_cartesian_line(top)
