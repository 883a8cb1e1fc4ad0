"""Arm: state, FK/IK through the kinematics service, and motions through the robot bridge.

Frames: every pose is ``T_base_tcp`` (4, 4) in the arm's base frame (``<arm>/panda_link0``), m.
"""

from __future__ import annotations

import itertools
import threading
import time
from typing import NamedTuple, Sequence

import numpy as np
import numpy.typing as npt

from pickbus.bus import keys
from pickbus.bus.compute_cost import charge
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose, pose_from_matrix
from pickbus.client._wait import result_for, wait_for
from pickbus.client.lease import lease_for
from pickbus.errors import BusTimeout, CodedError
from pickbus.geometry import FloatArray as Vec
from pickbus.v1 import kinematics_pb2 as K
from pickbus.v1 import robot_pb2 as R

__all__ = ["Arm", "ArmState", "MotionError", "KinematicsError"]

_ids = itertools.count(int(time.time() * 1000) % 1_000_000_000 * 1000)


class MotionError(CodedError):
    """A motion was refused by the bridge (``code`` is the RefusalCode name) or did not arrive."""


class KinematicsError(CodedError):
    """The kinematics service answered with an error (``code`` is the KinCode name)."""


class ArmState(NamedTuple):
    stamp_s: float     # bus time of the reading
    q: Vec             # rad (7,)
    dq: Vec            # rad/s (7,)


class Arm:
    """One arm over the bus. ``timeout_s`` arguments are bus-clock seconds. Thread-safe: several
    threads may command the arm at once (each waits for its own command's answer)."""

    def __init__(self, node: Node, arm: str = "blue", *, kin_timeout_s: float = 2.0) -> None:
        self.node = node
        self.arm = arm
        self._js = node.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=arm)
        self._ms = node.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=1, arm=arm)
        self._res = node.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=64, arm=arm)
        self._pub_target = node.publisher(keys.JOINT_TARGET, R.JointTarget, arm=arm)
        self._pub_traj = node.publisher(keys.JOINT_TRAJECTORY, R.JointTrajectory, arm=arm)
        self._pub_stop = node.publisher(keys.STOP, R.StopCommand, arm=arm)
        self._pub_recover = node.publisher(keys.RECOVER, R.RecoverCommand, arm=arm)
        self.kin_timeout_s = kin_timeout_s
        self.lease = lease_for(node, arm)   # motions carry its id; acquired on the first motion
        self._results: dict[int, R.CommandResult] = {}
        self._results_lock = threading.Lock()  # threads share the answers: see result_for
        self._settled_ns = 0  # bus time of the last arrival this client saw: plans start from a state after it

    # -- state and kinematics ------------------------------------------------------------------
    def state(self, timeout_s: float = 2.0, *, newer_than_ns: int = 0) -> ArmState:
        """The latest joint state; with ``newer_than_ns``, the first one stamped at or after that bus time
        (the joint state of a loaded subscriber can lag the motion state that reported an arrival)."""
        m = wait_for(self.node, self._js, lambda j: j.header.stamp_ns >= newer_than_ns, timeout_s,
                     f"joint state of {self.arm}")
        return ArmState(m.header.stamp_ns * 1e-9, np.asarray(m.position), np.asarray(m.velocity))

    def fk(self, q: Sequence[float] | None = None) -> Vec:
        """``T_base_tcp`` (4, 4) at ``q`` (default: the current state)."""
        qq = self.state().q if q is None else np.asarray(q, float)
        r = self.node.query(keys.FK, K.FKRequest(q=list(map(float, qq))), K.FKResponse, timeout_s=self.kin_timeout_s)
        if r.code != K.KIN_OK:
            raise KinematicsError(K.KinCode.Name(r.code), r.message)
        return matrix_from_pose(r.tcp)

    def jacobian(self, q: Sequence[float] | None = None) -> Vec:
        qq = self.state().q if q is None else np.asarray(q, float)
        r = self.node.query(keys.JACOBIAN, K.JacobianRequest(q=list(map(float, qq))), K.JacobianResponse,
                            timeout_s=self.kin_timeout_s)
        if r.code != K.KIN_OK:
            raise KinematicsError(K.KinCode.Name(r.code), r.message)
        return np.asarray(r.jacobian).reshape(6, 7)

    def ik(self, T_base_tcp: npt.ArrayLike, seed: Sequence[float] | None = None, solver: str = "production") -> Vec:
        """Joint angles for ``T_base_tcp``, near ``seed`` (default: the current state)."""
        T = np.asarray(T_base_tcp, float)
        s = self.state().q if seed is None else np.asarray(seed, float)
        req = K.IKRequest(target=pose_from_matrix(T), seed=list(map(float, s)), solver=solver,
                          rotation_matrix=T[:3, :3].ravel().tolist())
        r = self.node.query(keys.IK, req, K.IKResponse, timeout_s=self.kin_timeout_s)
        if r.code != K.KIN_OK:
            raise KinematicsError(K.KinCode.Name(r.code), r.message)
        return np.asarray(r.q)

    # -- motion --------------------------------------------------------------------------------
    def _await_result(self, cid: int, timeout_s: float) -> R.CommandResult:
        """The bridge's answer to ``cid``; answers to other commands are kept (they may come in any order)."""
        r2 = result_for(self._res, self._results, cid, max(5.0, timeout_s), lock=self._results_lock)
        if r2 is None:
            raise BusTimeout(f"robot/{self.arm} did not answer command {cid} (is the bridge running?)")
        if not r2.accepted:
            if r2.code == R.NOT_LEASE_HOLDER:  # a dead lease id: the next command acquires a new one
                self.lease.refused(self.lease.id, r2.message)
            raise MotionError(R.RefusalCode.Name(r2.code), r2.message)
        return r2

    def _await_arrival(self, cid: int, timeout_s: float) -> None:
        try:
            m = wait_for(self.node, self._ms, lambda m: m.command_id == cid and m.phase in
                         (R.MotionState.ARRIVED, R.MotionState.STOPPED), timeout_s, f"arrival of motion {cid}")
            self._settled_ns = max(self._settled_ns, m.header.stamp_ns)
        except BusTimeout as exc:
            raise MotionError("NOT_ARRIVED", str(exc)) from None

    def move_to_joints(self, q: npt.ArrayLike, *, velocity_scale: float = 1.0, timeout_s: float = 30.0,
                       wait: bool = True) -> int:
        """Go to ``q`` (rad) time-optimally; blocks until arrived (unless ``wait=False``). Returns the command id."""
        charge(self.node)  # a decision: its compute cost under lockstep (pickbus.bus.compute_cost)
        cid = next(_ids)
        self._pub_target.put(R.JointTarget(command_id=cid, position=np.asarray(q, float).tolist(), velocity_scale=velocity_scale,
                                        lease=self.lease.ensure()))
        self._await_result(cid, timeout_s)
        if wait:
            self._await_arrival(cid, timeout_s)
        return cid

    def move_to_pose(self, T_base_tcp: npt.ArrayLike, *, velocity_scale: float = 1.0, timeout_s: float = 30.0,
                     solver: str = "production") -> Vec:
        """IK then :meth:`move_to_joints`; returns the joint goal."""
        q = self.ik(T_base_tcp, solver=solver)
        self.move_to_joints(q, velocity_scale=velocity_scale, timeout_s=timeout_s)
        return q

    def execute(self, trajectory: R.JointTrajectory, *, timeout_s: float = 60.0, wait: bool = True) -> int:
        """Send a time-parameterised trajectory (preempts the running motion)."""
        charge(self.node)  # a decision: its compute cost under lockstep (pickbus.bus.compute_cost)
        cid = next(_ids)
        traj = R.JointTrajectory()
        traj.CopyFrom(trajectory)
        traj.command_id = cid
        traj.lease = self.lease.ensure()
        self._pub_traj.put(traj)
        self._await_result(cid, timeout_s)
        if wait:
            self._await_arrival(cid, timeout_s)
        return cid

    def plan(self, *, joint_goal: Sequence[float] | None = None, pose_goal: npt.ArrayLike | None = None,
             cartesian_line: bool = False, waypoints: Sequence[Sequence[float]] = (), velocity_scale: float = 1.0,
             allow_table_contact: bool = False) -> R.JointTrajectory:
        """A trajectory from the current state, planned by the kinematics service."""
        req = K.PlanRequest(start=list(map(float, self.state(newer_than_ns=self._settled_ns).q)), cartesian_line=cartesian_line,
                            velocity_scale=velocity_scale, allow_table_contact=allow_table_contact, arm=self.arm)
        for w in waypoints:
            req.waypoints.add(position=list(map(float, w)))
        if joint_goal is not None:
            req.joint_goal.position.extend(map(float, joint_goal))
        elif pose_goal is not None:
            req.pose_goal.CopyFrom(pose_from_matrix(np.asarray(pose_goal, float)))
        else:
            raise ValueError("plan needs joint_goal or pose_goal")
        r = self.node.query(keys.PLAN, req, K.PlanResponse, timeout_s=max(self.kin_timeout_s, 5.0))
        if r.code != K.KIN_OK:
            raise KinematicsError(K.KinCode.Name(r.code), r.message)
        return r.trajectory

    def move_cartesian_line(self, T_base_tcp: npt.ArrayLike, *, velocity_scale: float = 0.3, timeout_s: float = 30.0,
                            allow_table_contact: bool = True) -> None:
        """Straight TCP line to ``T_base_tcp`` (descend / lift), planned then executed."""
        traj = self.plan(pose_goal=T_base_tcp, cartesian_line=True, velocity_scale=velocity_scale,
                         allow_table_contact=allow_table_contact)
        self.execute(traj, timeout_s=timeout_s)

    def stop(self, timeout_s: float = 10.0) -> None:
        """Brake smoothly and hold; blocks until stopped."""
        cid = next(_ids)
        self._pub_stop.put(R.StopCommand(command_id=cid, lease=self.lease.id))   # a stop needs no lease
        self._await_result(cid, timeout_s)
        self._await_arrival(cid, timeout_s)

    def recover(self, timeout_s: float = 30.0) -> None:
        """Clear a robot error so it moves again (a real arm: libfranka's automatic error recovery after
        a reflex; the sim: nothing to clear). Blocks until the bridge answers; raises
        :class:`MotionError` (``NOT_READY`` with the reason) when it could not recover."""
        cid = next(_ids)
        self._pub_recover.put(R.RecoverCommand(command_id=cid, lease=self.lease.ensure()))   # only the holder recovers
        self._await_result(cid, timeout_s)
