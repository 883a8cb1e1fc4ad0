"""GripperService: one arm's hand as blocking operations with events (see the package docstring)."""

from __future__ import annotations

import itertools
import logging
import threading
import time

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.log import kv
from pickbus.v1 import gripper_pb2, robot_pb2

__all__ = ["GripperService"]

G = robot_pb2.GripperCommand
E = gripper_pb2.GripperEvent
_log = logging.getLogger("pickbus.gripper")


class GripperService:
    """Forwards commands to the bridge, waits until done on the bus clock, watches for lost objects."""

    def __init__(self, node: Node, arm: str, default_timeout_s: float = 5.0) -> None:
        self.node = node
        self.arm = arm
        self.timeout_s = default_timeout_s
        self._ids = itertools.count(int(time.time() * 1000) % 1_000_000 * 1_000_000)
        self._pub = node.publisher(keys.GRIPPER_COMMAND, G, arm=arm)
        self._events = node.publisher(keys.GRIPPER_EVENTS, E, arm=arm)
        self._results: dict[int, robot_pb2.CommandResult] = {}
        self._cond = node.clock.cond  # the node's one condition: its waits are on the bus clock
        self._holding = False
        self._releasing = False
        self._state: robot_pb2.GripperState | None = None
        node.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, self._on_result, arm=arm)
        node.subscribe(keys.GRIPPER_STATE, robot_pb2.GripperState, self._on_state, arm=arm)
        node.queryable(keys.GRIPPER_ACTION, G, gripper_pb2.GripperResult, self.command, workers=4, arm=arm)

    def _on_result(self, r: robot_pb2.CommandResult) -> None:
        if r.command_type != G.DESCRIPTOR.full_name:
            return
        with self._cond:
            self._results[r.command_id] = r
            if len(self._results) > 256:
                self._results.pop(next(iter(self._results)))
            self._cond.notify_all()

    def _event(self, kind: gripper_pb2.GripperEvent.Kind.ValueType, width: float, msg: str) -> None:
        self._events.put(E(kind=kind, width=width, message=msg))
        self.node.counters.inc(f"event_{E.Kind.Name(kind).lower()}")
        _log.info("gripper event", extra=kv(arm=self.arm, kind=E.Kind.Name(kind), width=round(width, 4)))

    def _on_state(self, s: robot_pb2.GripperState) -> None:
        with self._cond:
            self._state = s
            self._cond.notify_all()
        if s.is_grasped and not self._holding:
            self._holding = True
            self._event(E.GRASPED, s.width, "object held")
        elif self._holding and not s.is_grasped:
            self._holding = False
            if self._releasing:
                self._event(E.RELEASED, s.width, "hand opened")
            else:
                self.node.counters.inc("objects_lost")
                self._event(E.OBJECT_LOST, s.width, "held object lost: the width left the grasp band")

    def command(self, req: robot_pb2.GripperCommand) -> gripper_pb2.GripperResult:
        """Blocking: send ``req`` to the bridge and answer when the fingers have stopped."""
        cid = next(self._ids)
        cmd = G()
        cmd.CopyFrom(req)
        cmd.command_id = cid
        self._releasing = cmd.mode in (G.MOVE, G.HOMING, G.STOP)
        clock = self.node.clock
        t0 = clock.now()
        self._pub.put(cmd)
        wall_s = None if clock.lockstep else max(10.0, self.timeout_s * 20)
        result_key = keys.COMMAND_RESULT.expr(self.node.cell, self.arm)
        state_key = keys.GRIPPER_STATE.expr(self.node.cell, self.arm)
        with self._cond:
            if not clock.wait(lambda: cid in self._results, timeout_s=max(10.0, self.timeout_s * 20),
                              wall_timeout_s=wall_s, on=(result_key,)):
                return gripper_pb2.GripperResult(ok=False, command_id=cid, message="the bridge did not answer")
            res = self._results.pop(cid)
        if not res.accepted:
            return gripper_pb2.GripperResult(ok=False, code=res.code, message=res.message, command_id=cid)
        if cmd.mode == G.STOP:
            return gripper_pb2.GripperResult(ok=True, command_id=cid, message="stopped")
        def stopped() -> bool:
            st = self._state
            return st is not None and st.command_id == cid and not st.is_moving

        with self._cond:
            if not clock.wait(stopped, timeout_s=max(0.0, t0 + self.timeout_s - clock.now()), wall_timeout_s=wall_s,
                              on=(state_key,)):
                w = self._state.width if self._state is not None else 0.0
                return gripper_pb2.GripperResult(ok=False, width=w, command_id=cid,
                                                 message=f"fingers still moving after {self.timeout_s} s")
            s = self._state
        if s is None:  # stopped() said otherwise: never
            return gripper_pb2.GripperResult(ok=False, command_id=cid, message="no gripper state")
        dur = clock.now() - t0
        if cmd.mode == G.GRASP:
            msg = "object held" if s.is_grasped else f"nothing held: width {s.width:.4f} m outside the band"
            return gripper_pb2.GripperResult(ok=s.is_grasped, is_grasped=s.is_grasped, width=s.width,
                                             duration_s=dur, command_id=cid, message=msg)
        return gripper_pb2.GripperResult(ok=True, is_grasped=s.is_grasped, width=s.width, duration_s=dur,
                                         command_id=cid, message="done")


