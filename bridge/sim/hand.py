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
    """What the hand needs from the sim arm (the physics ramps the finger reference at ``speed``)."""

    def gripper_width(self) -> float: ...

    def set_gripper(self, width_target: float, force_limit: float, speed: float | None = None) -> object: ...


class HandState(NamedTuple):
    width: float      # m
    speed: float      # m/s
    force: float      # N, commanded grasp force (0 unless grasping)
    is_grasped: bool
    is_moving: bool
    command_id: int


class SimHand:
    """Franka Hand operations on top of :class:`FingerDrive`. ``force`` is the squeeze per finger (N)."""

    def __init__(self, drive: FingerDrive, max_width: float) -> None:
        self.drive = drive
        self.max_width = max_width
        self.mode = G.STOP
        self.target = drive.gripper_width()
        self.force = 0.0
        self.band = (0.0, 0.0)
        self.command_id = 0
        self.width = self.target
        self.speed = 0.0
        self._t = 0.0
        self._stall_t = 0.0
        self._grasped = False
        self._moving = False

    def command(self, cmd: robot_pb2.GripperCommand) -> None:
        self.command_id = cmd.command_id
        self._stall_t = 0.0
        self._t = 0.0
        self._grasped = False
        self._moving = True
        if cmd.mode == G.HOMING:
            self.mode, self.target, self.force = G.MOVE, self.max_width, 0.0
            self.drive.set_gripper(self.target, _MOVE_FORCE, 0.1)
        elif cmd.mode == G.MOVE:
            self.mode, self.target, self.force = G.MOVE, cmd.width, 0.0
            self.drive.set_gripper(self.target, _MOVE_FORCE, cmd.speed)
        elif cmd.mode == G.GRASP:
            self.mode, self.target, self.force = G.GRASP, 0.0, cmd.force  # close until the object stops us
            self.band = (cmd.width - cmd.epsilon_inner, cmd.width + cmd.epsilon_outer)
            self.drive.set_gripper(0.0, cmd.force, cmd.speed)
        else:  # STOP: hold where the fingers are
            self.mode, self.force = G.STOP, 0.0
            self.target = self.drive.gripper_width()
            self.drive.set_gripper(self.target, _MOVE_FORCE, 0.1)
            self._moving = False

    def step(self, dt: float) -> HandState:
        """Update the measured state after ``dt`` s of sim time."""
        w = self.drive.gripper_width()
        self.speed = (w - self.width) / dt if dt > 0 else 0.0
        self.width = w
        self._t += dt
        stalled = abs(self.speed) < _STALL_SPEED
        self._stall_t = self._stall_t + dt if stalled else 0.0
        settled = self._t > _STALL_TIME and self._stall_t > _STALL_TIME
        if self._moving and self.mode == G.MOVE:
            self._moving = not (abs(w - self.target) < 0.001 or settled)
        elif self._moving and self.mode == G.GRASP:
            self._moving = not settled
        if self.mode == G.GRASP and not self._moving:
            self._grasped = self.band[0] <= w <= self.band[1]
        return HandState(w, self.speed, self.force if self.mode == G.GRASP else 0.0, self._grasped,
                         self._moving, self.command_id)
