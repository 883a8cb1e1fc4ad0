"""The Franka Hand's semantics on the simulated fingers (what libfranka's Gripper does on the real one).

- MOVE(width, speed): position the fingers; done when the width is reached or they stall.
- GRASP(width, speed, force, eps_inner, eps_outer): close at ``speed`` until the fingers stall on
  an object, then squeeze with ``force``; grasped while ``width - eps_inner <= w <= width + eps_outer``.
- STOP: hold the fingers where they are, releasing the grasp force.
- HOMING: open fully.

Times are sim seconds: :meth:`SimHand.step` is called once per physics step with its ``dt``.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

from pickbus.v1 import robot_pb2

__all__ = ["SimHand", "FingerDrive", "HandState"]

G = robot_pb2.GripperCommand
_MOVE_FORCE = 70.0      # N force limit while positioning (the hand's continuous force)
_STALL_SPEED = 0.002    # m/s: fingers considered stalled below this
_STALL_TIME = 0.06      # s of stall before a grasp is judged


class FingerDrive(Protocol):
    """What the hand needs from the sim arm."""

    def gripper_width(self) -> float: ...

    def set_gripper(self, width_target: float, force_limit: float) -> object: ...


class HandState(NamedTuple):
    width: float
    speed: float
    force: float
    is_grasped: bool
    is_moving: bool
    command_id: int


class SimHand:
    def __init__(self, drive: FingerDrive, max_width: float) -> None:
        self.drive = drive
        self.max_width = max_width
        self.mode = G.STOP
        w = drive.gripper_width()
        self.ref = w
        self.target = w
        self.speed_cmd = 0.1
        self.force = 0.0
        self.band = (0.0, 0.0)
        self.command_id = 0
        self.width = w
        self.speed = 0.0
        self._stall_t = 0.0
        self._grasped = False
        self._moving = False

    def command(self, cmd: robot_pb2.GripperCommand) -> None:
        self.command_id = cmd.command_id
        self._stall_t = 0.0
        self._grasped = False
        if cmd.mode == G.HOMING:
            self.mode, self.target, self.speed_cmd, self.force = G.MOVE, self.max_width, 0.1, 0.0
        elif cmd.mode == G.MOVE:
            self.mode, self.target, self.speed_cmd, self.force = G.MOVE, cmd.width, cmd.speed, 0.0
        elif cmd.mode == G.GRASP:
            self.mode, self.speed_cmd, self.force = G.GRASP, cmd.speed, cmd.force
            self.target = 0.0  # close until the object stops the fingers
            self.band = (cmd.width - cmd.epsilon_inner, cmd.width + cmd.epsilon_outer)
        else:  # STOP
            self.mode, self.force = G.STOP, 0.0
            self.target = self.ref = self.drive.gripper_width()
        self._moving = self.mode != G.STOP

    def step(self, dt: float) -> HandState:
        w = self.drive.gripper_width()
        self.speed = (w - self.width) / dt if dt > 0 else 0.0
        self.width = w
        # ramp the finger reference towards the target at the commanded speed
        d = self.target - self.ref
        step = self.speed_cmd * dt
        self.ref = self.target if abs(d) <= step else self.ref + step * (1 if d > 0 else -1)
        if self.mode == G.GRASP:
            self.drive.set_gripper(self.ref, self.force)
        elif self.mode == G.MOVE:
            self.drive.set_gripper(self.ref, _MOVE_FORCE)
        else:
            self.drive.set_gripper(self.ref, _MOVE_FORCE)
        stalled = abs(self.speed) < _STALL_SPEED
        self._stall_t = self._stall_t + dt if stalled else 0.0
        if self.mode == G.MOVE:
            reached = abs(w - self.target) < 0.001
            self._moving = not (self.ref == self.target and (reached or self._stall_t > _STALL_TIME))
        elif self.mode == G.GRASP:
            settled = self._stall_t > _STALL_TIME and (self.ref < w - 0.002 or self.ref == self.target)
            if settled:
                self._moving = False
            self._grasped = (not self._moving) and self.band[0] <= w <= self.band[1]
        else:
            self._moving = False
        return HandState(w, self.speed, self.force if self.mode == G.GRASP else 0.0, self._grasped,
                         self._moving, self.command_id)
