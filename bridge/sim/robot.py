"""SimRobot: one simulated Panda arm + hand behind :class:`~bridge.interface.RobotInterface`."""

from __future__ import annotations

import numpy as np

from bridge.interface import Action, Applied, InProcessRobot, Observation, RobotSpec
from bridge.sim.hand import HandState, SimHand
from bridge.sim.physics import SimCell
from bridge.sim.realism.robot import RobotNoise
from pickbus.v1 import robot_pb2
from pickbus.world.config import WorldConfig
from pickbus.kin.panda import PandaModel

__all__ = ["SimRobot", "spec_from_world"]

JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))


def spec_from_world(world: WorldConfig, control_period_s: float) -> RobotSpec:
    """The arm's limits from the one world config."""
    p = world.panda
    return RobotSpec(
        joint_names=JOINT_NAMES,
        lower=np.asarray(p.joint_lower, float),
        upper=np.asarray(p.joint_upper, float),
        max_velocity=np.asarray(p.velocity_limit, float),
        max_acceleration=np.asarray(p.acceleration_limit, float),
        max_jerk=np.asarray(p.jerk_limit, float),
        gripper_max_width=p.gripper.width_max,
        gripper_max_force=p.gripper.max_force,
        control_period_s=control_period_s,
        kinematics=PandaModel.from_world(world),
    )


class SimRobot(InProcessRobot):
    """Reads and drives one arm of a :class:`SimCell`; the cell's owner steps the physics."""

    def __init__(self, cell: SimCell, team: str, world: WorldConfig, noise: RobotNoise | None = None) -> None:
        self.name = team
        self._noise = noise  #: realism: the readings' measurement noise (None = exact)
        self._cell = cell
        self._arm = cell.arm(team)
        self._spec = spec_from_world(world, cell.timestep)
        self._hand = SimHand(self._arm, self._spec.gripper_max_width)
        self._hand_state: HandState = self._hand.step(cell.timestep)

    def observe(self) -> Observation:
        h = self._hand_state
        obs = Observation(
            stamp_ns=int(round(self._cell.time * 1e9)),
            q=self._arm.q(), dq=self._arm.dq(), tau_ext=self._arm.tau_ext(),
            gripper_width=h.width, gripper_speed=h.speed, gripper_force=h.force,
            is_grasped=h.is_grasped, gripper_moving=h.is_moving, gripper_command_id=h.command_id,
        )
        return obs if self._noise is None else self._noise.apply(obs)

    def send_action(self, action: Action) -> Applied:
        q = np.asarray(action.q_ref, float)
        safe = np.minimum(np.maximum(q, self._spec.lower), self._spec.upper)  # np.clip, at a third of its cost
        clipped = bool((safe != q).any())
        self._arm.set_position_target(safe)
        return Applied(q_ref=safe, clipped=clipped)

    def send_gripper(self, cmd: robot_pb2.GripperCommand) -> None:
        self._hand.command(cmd)

    def step_hand(self, dt: float) -> None:
        """Advance the hand's state machine by one physics step (called by the sim loop)."""
        self._hand_state = self._hand.step(dt)
