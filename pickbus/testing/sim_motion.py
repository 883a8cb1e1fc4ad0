"""The strategy's :class:`~pickbus.services.strategy.motion.Motion` run in-process on a :class:`SimCell`.

:class:`SimMotion` keeps every planning part of ``Motion`` (local IK, straight TCP lines by
damped least squares, their minimum-jerk timing, the force estimate from external joint torques,
the lag check) and replaces only the bus: a joint path is followed by setting the joint servo
references step by step (linear between the path points, as the bridge's tracker does at its
2 ms step), the gripper moves the sim fingers like the sim hand (70 N while positioning).
With it a stacking routine (``place_block``, ``retreat_from_top``) can be replayed on physics
that starts from any arrangement of blocks, e.g. a tall stack built directly by :func:`build_stack`.

Reads and writes the sim state directly: tests and benches only.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field

import mujoco
import numpy as np
import numpy.typing as npt

from pickbus.bridge.sim.physics import SimCell
from pickbus.bus.counters import Counters
from pickbus.geometry import FloatArray as F64
from pickbus.kin.contact import tcp_force, tcp_lag_z
from pickbus.kin.dls_line import JointBounds
from pickbus.kin.ik import make_solver
from pickbus.kin.panda import PandaModel
from pickbus.services.strategy.motion import GuardResult, Motion, MotionFailed
from pickbus.v1 import robot_pb2 as R
from pickbus.world.config import WorldConfig

__all__ = ["SimMotion", "Contact", "build_stack", "hold_block", "block_pose_base"]

_MOVE_FORCE = 70.0  # N per finger while the hand positions (as bridge/sim/hand.py)


@dataclass(frozen=True)
class Contact:
    """One hand-block contact seen during a motion: sim time (s), hand geom body, block name,
    normal force (N), the gripper opening then (m) and the label of the motion it happened in."""

    t_s: float
    body: str
    block: str
    force_n: float
    width_m: float
    during: str


@dataclass
class _Node:
    """What stacking code reads from ``motion.node``: counters and a clock."""

    counters: Counters = field(default_factory=Counters)


class SimMotion(Motion):
    """``Motion`` on an in-process sim cell (see the module doc). ``contacts`` collects every
    contact between the hand (hand, fingers) and a block while it moves, tagged with ``label``."""

    def __init__(self, cell: SimCell, world: WorldConfig, team: str) -> None:  # no bus: no super().__init__
        self.cell = cell
        self.team = team
        self.sim_arm = cell.arm(team)
        self.node = _Node()  # type: ignore[assignment]  # counters only: the rig has no bus
        self.model = PandaModel.from_world(world)
        self.ik = make_solver("production", self.model)
        self.vel_limit = np.asarray(world.panda.velocity_limit, float)
        self.acc_limit = np.asarray(world.panda.acceleration_limit, float)
        self.lower = np.asarray(world.panda.joint_lower, float)
        self.upper = np.asarray(world.panda.joint_upper, float)
        self.bounds = JointBounds(self.lower, self.upper, self.vel_limit, self.acc_limit)
        self.stop_event = threading.Event()
        self.held_band = world.panda.gripper.held_width
        self.contacts: list[Contact] = []
        self.label = ""
        m = cell.model
        hand_bodies = {b for b in cell.index.arms[team].body_ids.tolist()
                       if any(k in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "")
                              for k in ("hand", "finger"))}
        self._hand_bodies = hand_bodies
        self._block_bodies = {int(m.body(f"block_{s.block_id}").id): s.name for s in world.block_specs}

    # -- sim stepping --------------------------------------------------------------------------

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, recording hand-block contacts."""
        for _ in range(n):
            self.cell.step(1)
            self._log_contacts()

    def _log_contacts(self) -> None:
        m, d = self.cell.model, self.cell.data
        f6 = np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            b1, b2 = int(m.geom_bodyid[c.geom1]), int(m.geom_bodyid[c.geom2])
            for hb, bb in ((b1, b2), (b2, b1)):
                if hb in self._hand_bodies and bb in self._block_bodies:
                    mujoco.mj_contactForce(m, d, i, f6)
                    name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, hb) or ""
                    self.contacts.append(Contact(self.cell.time, name, self._block_bodies[bb], float(abs(f6[0])),
                                                 self.sim_arm.gripper_width(), self.label))

    def now(self) -> float:
        return self.cell.time

    def sleep(self, dt_s: float) -> None:
        self.step(max(1, int(round(dt_s / self.cell.timestep))))

    # -- state ---------------------------------------------------------------------------------

    def q(self) -> F64:
        return self.sim_arm.q()

    def tcp_force(self) -> F64 | None:
        return tcp_force(self.q(), self.sim_arm.tau_ext(), self.model)

    def mean_force(self, dur_s: float = 0.06) -> F64:
        acc = []
        for _ in range(max(1, int(round(dur_s / self.cell.timestep)))):
            self.step(1)
            f = self.tcp_force()
            if f is not None:
                acc.append(f)
        out: F64 = np.mean(acc, axis=0)
        return out

    def tcp_lag(self) -> float:
        return tcp_lag_z(self.q(), self.sim_arm.position_target(), self.model)

    # -- motions -------------------------------------------------------------------------------

    def follow(self, times: npt.ArrayLike, qs: npt.ArrayLike, *, t0_delay: float = 0.0, wait: bool = False,
               guard: R.ContactGuard | None = None) -> int:
        """Follow the path to its end (always waits), then let the servos settle 0.1 s (``guard``
        ignored: :meth:`guarded_line` checks contact itself every physics step)."""
        T_ = np.asarray(times, float) + t0_delay
        Q = np.asarray(qs, float)
        t0 = self.cell.time
        dt = self.cell.timestep
        t = 0.0
        while t < float(T_[-1]):
            t += dt
            self.sim_arm.set_position_target(np.array([np.interp(t, T_, Q[:, j]) for j in range(7)]))
            self.step(1)
        self.sim_arm.set_position_target(Q[-1])
        self.step(int(0.1 / dt))
        return int((self.cell.time - t0) * 1e3)

    def joints(self, q: npt.ArrayLike, *, velocity_scale: float = 1.0, timeout_s: float = 20.0, wait: bool = True) -> int:
        q1 = np.clip(np.asarray(q, float), self.lower + 1e-4, self.upper - 1e-4)
        q0 = self.q()
        dq = np.abs(q1 - q0)
        dur = max(0.2, float(np.max(1.875 * dq / (self.vel_limit * velocity_scale * 0.5))))
        tau = np.linspace(0.0, 1.0, max(2, int(dur / 0.02)))
        s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
        return self.follow(tau * dur, q0 + s[:, None] * (q1 - q0))

    def halt(self) -> None:
        self.sim_arm.set_position_target(self.q())
        self.step(int(0.05 / self.cell.timestep))

    def guarded_line(self, T_goal: npt.ArrayLike, *, max_speed: float = 0.03, threshold_n: float = 3.0,
                     lag_m: float = 0.0, timeout_s: float = 15.0) -> GuardResult:
        """As ``Motion.guarded_line``: follow the line, stop on a force change or on lag."""
        f0 = self.mean_force(0.05)
        lag0 = self.tcp_lag() if lag_m > 0 else 0.0
        times, qs = self.plan_line(T_goal, velocity_scale=0.5, max_speed=max_speed)
        dt = self.cell.timestep
        t, contact, by, dfz, lag_max = 0.0, False, "", 0.0, 0.0
        while t < float(times[-1]) + 0.3:
            t += dt
            self.sim_arm.set_position_target(np.array([np.interp(t, times, qs[:, j]) for j in range(7)]))
            self.step(1)
            by, dfz, lag = self.guard_check(f0, threshold_n, lag0, lag_m)
            lag_max = max(lag_max, lag)
            if by:
                contact = True
                break
        t_c = self.cell.time
        if contact:
            self.halt()
        return GuardResult(contact, self.tcp(), dfz, t_c, lag_max, by)

    # -- gripper -------------------------------------------------------------------------------

    def open(self, width: float = 0.08, speed: float = 0.1) -> float:
        self.sim_arm.set_gripper(width, _MOVE_FORCE, speed)
        for _ in range(int(3.0 / self.cell.timestep)):
            self.step(1)
            if not self.sim_arm.gripper_moving() and abs(self.sim_arm.gripper_width() - width) < 0.001:
                break
        return self.sim_arm.gripper_width()

    def grasp(self, width: float, force: float = 40.0, speed: float = 0.1, eps: float = 0.01) -> bool:
        self.sim_arm.set_gripper(0.0, force, speed)
        self.step(int(1.0 / self.cell.timestep))
        return abs(self.sim_arm.gripper_width() - width) <= eps

    def width(self) -> float:
        return self.sim_arm.gripper_width()

    def holding(self) -> bool:
        lo, hi = self.held_band
        return bool(lo <= self.sim_arm.gripper_width() <= hi)


# -- arranging blocks --------------------------------------------------------------------------------


def _block_id(cell: SimCell, name: str) -> int:
    for s in cell.world.block_specs:
        if s.name == name:
            return s.block_id
    raise MotionFailed("truth", f"no block {name!r}")


def _set_block(cell: SimCell, name: str, T_world: F64) -> None:
    ix = cell.index
    bid = _block_id(cell, name)
    adr, dof = ix.block_qpos_adr[bid], ix.block_dof_adr[bid]
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(T_world[:3, :3]).reshape(9))
    cell.data.qpos[adr:adr + 3] = T_world[:3, 3]
    cell.data.qpos[adr + 3:adr + 7] = q
    cell.data.qvel[dof:dof + 6] = 0.0


def _yaw_matrix(yaw: float) -> F64:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def build_stack(cell: SimCell, world: WorldConfig, team: str, names: list[str], site_base: F64,
                yaws: list[float], offsets_m: list[F64], gap_m: float = 0.0005) -> None:
    """Put ``names`` upright on top of each other on the surface at ``site_base`` (x, y, z; team
    base frame), block ``i`` turned by ``yaws[i]`` and shifted by ``offsets_m[i]`` (2,) from the
    axis, each ``gap_m`` above the one below (they settle); then let them settle for 1 s."""
    T_wb = world.T_world_base(team)
    e = world.blocks.edge
    for i, name in enumerate(names):
        T = np.eye(4)
        T[:3, :3] = T_wb[:3, :3] @ _yaw_matrix(yaws[i])
        p = np.array([site_base[0] + offsets_m[i][0], site_base[1] + offsets_m[i][1],
                      site_base[2] + (i + 0.5) * e + (i + 1) * gap_m, 1.0])
        T[:3, 3] = (T_wb @ p)[:3]
        _set_block(cell, name, T)
    cell.forward()
    cell.step(int(1.0 / cell.timestep))


def hold_block(motion: SimMotion, world: WorldConfig, name: str, T_base_tcp: F64, block_R_base: F64,
               offset_tcp: npt.ArrayLike = (0.0, 0.0, 0.0), force: float = 40.0) -> bool:
    """Put the arm at ``T_base_tcp`` (IK) with block ``name`` between the open fingers, its centre
    at ``offset_tcp`` (m, TCP frame) from the TCP, turned to ``block_R_base`` (3x3, base frame),
    and grasp it. True if held."""
    cell = motion.cell
    q = motion.solve(T_base_tcp)
    ix = cell.index.arms[motion.team]
    cell.data.qpos[ix.qpos_adr] = q
    cell.data.qvel[ix.dof_adr] = 0.0
    motion.sim_arm.set_position_target(q)
    T_wb = world.T_world_base(motion.team)
    T = np.eye(4)
    T[:3, :3] = T_wb[:3, :3] @ block_R_base
    p = T_base_tcp[:3, 3] + T_base_tcp[:3, :3] @ np.asarray(offset_tcp, float)
    T[:3, 3] = (T_wb @ np.append(p, 1.0))[:3]
    e = world.blocks.edge
    cell.data.qpos[ix.finger_qpos_adr] = 0.5 * e + 0.0005  # fingers just off the faces
    cell.data.qvel[ix.finger_dof_adr] = 0.0
    motion.sim_arm.set_gripper(0.0, force, 0.05)
    for _ in range(int(0.15 / cell.timestep)):  # hold the block in place until the pads squeeze it
        _set_block(cell, name, T)
        cell.forward()
        motion.step(1)
    motion.step(int(0.3 / cell.timestep))
    return motion.holding()


def block_pose_base(cell: SimCell, world: WorldConfig, team: str, name: str) -> F64:
    """Truth ``T_base_block`` of block ``name`` (4x4)."""
    T_bw = np.linalg.inv(world.T_world_base(team))
    bid = _block_id(cell, name)
    b = next(b for b in cell.truth() if b.block_id == bid)
    return np.asarray(T_bw @ b.T_world_block, float)
