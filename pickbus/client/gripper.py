"""Gripper: the Franka Hand through the gripper service (move, grasp, open, stop, state, events).

Widths in m, speeds in m/s, forces in N. Blocking calls return when the fingers have stopped.
"""

from __future__ import annotations

from pickbus.bus import keys
from pickbus.bus.compute_cost import charge
from pickbus.bus.node import Node
from pickbus.client._wait import wait_for
from pickbus.client.lease import lease_for
from pickbus.errors import CodedError
from pickbus.v1 import gripper_pb2, robot_pb2 as R

__all__ = ["Gripper", "GripperError"]

G = R.GripperCommand


class GripperError(CodedError):
    """The bridge refused a gripper command (``code`` is the RefusalCode name) or it did not finish."""


class Gripper:
    """One arm's hand; needs the gripper service (``pickbus gripper``) and the bridge."""

    def __init__(self, node: Node, arm: str = "blue", *, timeout_s: float = 10.0) -> None:
        self.node = node
        self.arm = arm
        self.timeout_s = timeout_s
        self._gs = node.subscribe(keys.GRIPPER_STATE, R.GripperState, queue_size=1, arm=arm)
        self._ev = node.subscribe(keys.GRIPPER_EVENTS, gripper_pb2.GripperEvent, queue_size=32, arm=arm)
        self.lease = lease_for(node, arm)   # the arm's lease: the gripper service forwards its id to the bridge

    def state(self, timeout_s: float = 2.0) -> R.GripperState:
        return wait_for(self.node, self._gs, lambda _: True, timeout_s, f"gripper state of {self.arm}")

    def _call(self, cmd: R.GripperCommand) -> gripper_pb2.GripperResult:
        if cmd.mode != G.STOP:
            charge(self.node)  # a decision: its compute cost under lockstep (pickbus.bus.compute_cost)
        cmd.lease = self.lease.ensure()
        r = self.node.query(keys.GRIPPER_ACTION, cmd, gripper_pb2.GripperResult, arm=self.arm, timeout_s=self.timeout_s)
        if r.code != R.REFUSAL_NONE:
            raise GripperError(R.RefusalCode.Name(r.code), r.message)
        return r

    def move(self, width: float, speed: float = 0.1) -> float:
        """Move the fingers to ``width``; returns the measured width."""
        r = self._call(G(mode=G.MOVE, width=width, speed=speed))
        if not r.ok:
            raise GripperError("NOT_FINISHED", r.message)
        return r.width

    def open(self) -> float:
        return self.move(0.08, 0.1)

    def grasp(self, width: float, speed: float = 0.1, force: float = 40.0, epsilon_inner: float = 0.01,
              epsilon_outer: float = 0.01) -> bool:
        """Close on an object of ``width``; True if the fingers stopped inside the band."""
        r = self._call(G(mode=G.GRASP, width=width, speed=speed, force=force, epsilon_inner=epsilon_inner,
                         epsilon_outer=epsilon_outer))
        return bool(r.is_grasped)

    def stop(self) -> None:
        self._call(G(mode=G.STOP))

    def is_grasped(self) -> bool:
        return bool(self.state().is_grasped)

    def events(self) -> list[gripper_pb2.GripperEvent]:
        """Events (GRASPED, RELEASED, OBJECT_LOST) since the last call."""
        return self._ev.drain()
