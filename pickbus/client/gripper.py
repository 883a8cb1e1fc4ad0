"""Gripper: the Franka Hand over the bus (move, grasp, open, stop, state). Widths in m, force in N."""

from __future__ import annotations

import itertools
import time

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.client._wait import wait_for
from pickbus.errors import BusTimeout, PickbusError
from pickbus.v1 import robot_pb2 as R

__all__ = ["Gripper", "GripperError"]

G = R.GripperCommand
_ids = itertools.count(int(time.time() * 1000) % 1_000_000_000 * 1000 + 500_000_000)


class GripperError(PickbusError):
    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


class Gripper:
    """One arm's hand. Blocking calls wait until the fingers stop (bus-clock ``timeout_s``)."""

    def __init__(self, node: Node, arm: str = "blue") -> None:
        self.node = node
        self.arm = arm
        c = node.cell
        self._gs = node.subscribe(keys.key("gripper_state", c, arm=arm), R.GripperState, queue_size=1)
        self._res = node.subscribe(keys.key("command_result", c, arm=arm), R.CommandResult, queue_size=64)
        self._pub = node.publisher(keys.key("gripper_command", c, arm=arm), R.GripperCommand)

    def state(self, timeout_s: float = 2.0) -> R.GripperState:
        return wait_for(self.node, self._gs, lambda _: True, timeout_s, f"gripper state of {self.arm}")

    def _send(self, cmd: R.GripperCommand, timeout_s: float, wait: bool) -> R.GripperState | None:
        cid = next(_ids)
        cmd.command_id = cid
        self._pub.put(cmd)
        end = time.monotonic() + max(5.0, timeout_s)
        while True:
            try:
                r = self._res.recv(timeout_s=max(0.01, end - time.monotonic()))
            except BusTimeout:
                raise BusTimeout(f"robot/{self.arm} did not answer gripper command {cid}") from None
            if r.command_id == cid:
                if not r.accepted:
                    raise GripperError(R.RefusalCode.Name(r.code), r.message)
                break
        if not wait:
            return None
        return wait_for(self.node, self._gs, lambda g: g.command_id == cid and not g.is_moving, timeout_s,
                        f"gripper command {cid}")

    def move(self, width: float, speed: float = 0.1, *, timeout_s: float = 5.0, wait: bool = True) -> float:
        """Move the fingers to ``width``; returns the measured width."""
        st = self._send(G(mode=G.MOVE, width=width, speed=speed), timeout_s, wait)
        return st.width if st is not None else float("nan")

    def open(self, timeout_s: float = 5.0) -> float:
        return self.move(0.08, 0.1, timeout_s=timeout_s)

    def grasp(self, width: float, speed: float = 0.1, force: float = 40.0, epsilon_inner: float = 0.01,
              epsilon_outer: float = 0.01, *, timeout_s: float = 5.0) -> bool:
        """Close on an object of ``width``; True if the fingers stopped inside the band."""
        st = self._send(G(mode=G.GRASP, width=width, speed=speed, force=force, epsilon_inner=epsilon_inner,
                          epsilon_outer=epsilon_outer), timeout_s, True)
        return bool(st is not None and st.is_grasped)

    def stop(self, timeout_s: float = 2.0) -> None:
        self._send(G(mode=G.STOP), timeout_s, False)

    def is_grasped(self) -> bool:
        return bool(self.state().is_grasped)
