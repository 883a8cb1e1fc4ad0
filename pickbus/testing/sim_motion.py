"""The strategy's :class:`~services.strategy.motion.Motion` run in-process on a :class:`SimCell`.

:class:`SimArmPort` is the motion layer's arm port (:class:`~services.strategy.arm_port.ArmPort`)
on an arm of the sim cell, and :class:`SimMotion` the ``Motion`` built on it: every planning part
of ``Motion`` (local IK, straight TCP lines by damped least squares, their minimum-jerk timing, the
force estimate from external joint torques, the lag check) runs as on the cell, and only the port
differs from the bus's: a joint path is followed by setting the joint servo references step by
step (linear between the path points, as the bridge's tracker does at its 2 ms step), the gripper
moves the sim fingers like the sim hand (70 N while positioning). With it a stacking routine
(``place_block``, ``retreat_from_top``) can be replayed on physics that starts from any arrangement
of blocks, e.g. a tall stack built directly by :func:`build_stack`.

Reads and writes the sim state directly: tests and benches only.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Callable, TypeVar

import mujoco
import numpy as np
import numpy.typing as npt

from bridge.sim.physics import SimCell
from pickbus.bus.counters import Counters
from pickbus.geometry import FloatArray as F64
from pickbus.kin.ik import make_solver
from pickbus.kin.panda import PandaModel
from services.strategy.arm_port import ArmPort, GuardCheck, GuardStop, JointReadings, MotionFailed
from services.strategy.motion import Motion
from pickbus.v1 import robot_pb2 as R
from pickbus.world.config import WorldConfig

__all__ = ["SimMotion", "SimArmPort", "Contact", "build_stack", "hold_block", "block_pose_base"]

T = TypeVar("T")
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


class SimArmPort(ArmPort):
    """An arm of an in-process sim cell as the strategy's :class:`.motion.Motion` port (see the
    module doc). ``contacts`` collects every contact between the hand (hand, fingers) and a block
    while it moves, tagged with ``label``."""

    def __init__(self, cell: SimCell, world: WorldConfig, team: str) -> None:
        self.cell = cell
        self.team = team
        self.sim_arm = cell.arm(team)
        self.counters = Counters()  # the rig has no bus: its counters only
        self.stop_event = threading.Event()
        self.model = PandaModel.from_world(world)
        self._ik = make_solver("production", self.model)
        self.vel_limit = np.asarray(world.panda.velocity_limit, float)
        self.held_band = world.panda.gripper.held_width
        self.contacts: list[Contact] = []
        self.label = ""
        m = cell.model
        self._hand_bodies = {b for b in cell.index.arms[team].body_ids.tolist()
                             if any(k in (mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or "")
                                    for k in ("hand", "finger"))}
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

    # -- time ----------------------------------------------------------------------------------

    def now(self) -> float:
        return self.cell.time

    def sleep_until(self, t_s: float, wall_timeout_s: float | None = None) -> None:
        self.step(max(1, int(round((t_s - self.cell.time) / self.cell.timestep))))

    def poll(self, dur_s: float, read: Callable[[], T | None]) -> list[T]:
        """``read()`` after every physics step for ``dur_s``."""
        acc: list[T] = []
        for _ in range(max(1, int(round(dur_s / self.cell.timestep)))):
            self.step(1)
            v = read()
            if v is not None:
                acc.append(v)
        return acc

    # -- readings ------------------------------------------------------------------------------

    def q(self) -> F64:
        return self.sim_arm.q()

    def readings(self) -> JointReadings:
        return JointReadings(self.sim_arm.q(), self.sim_arm.tau_ext(), self.sim_arm.position_target())

    # -- commands ------------------------------------------------------------------------------

    def follow(self, times: F64, qs: F64, *, wait: bool, timeout_s: float,
               guard: R.ContactGuard | None = None) -> int:
        """Follow the path to its end (always waits), then let the servos settle 0.1 s (``guard``
        ignored: :meth:`follow_guarded` checks contact itself every physics step)."""
        T_ = np.asarray(times, float)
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

    def move_joints(self, q: F64, *, velocity_scale: float, timeout_s: float, wait: bool) -> int:
        """A minimum-jerk joint path at half the scaled velocity limit (the bridge's is time-optimal)."""
        q0 = self.q()
        dq = np.abs(q - q0)
        dur = max(0.2, float(np.max(1.875 * dq / (self.vel_limit * velocity_scale * 0.5))))
        tau = np.linspace(0.0, 1.0, max(2, int(dur / 0.02)))
        s = 10 * tau ** 3 - 15 * tau ** 4 + 6 * tau ** 5
        return self.follow(tau * dur, q0 + s[:, None] * (q - q0), wait=True, timeout_s=timeout_s)

    def follow_guarded(self, times: F64, qs: F64, guard: R.ContactGuard, check: GuardCheck,
                       timeout_s: float) -> GuardStop:
        """Follow the path (and 0.3 s past its end), running ``check`` after every physics step."""
        dt = self.cell.timestep
        t, contact, by, dfz, lag_max = 0.0, False, "", 0.0, 0.0
        while t < float(times[-1]) + 0.3:
            t += dt
            self.sim_arm.set_position_target(np.array([np.interp(t, times, qs[:, j]) for j in range(7)]))
            self.step(1)
            by, dfz, lag = check()
            lag_max = max(lag_max, lag)
            if by:
                contact = True
                break
        t_c = self.cell.time
        if contact:
            self.halt()
        return GuardStop(contact, by, dfz, lag_max, t_c, False)

    def wait_motion(self, cid: int, timeout_s: float) -> bool:
        return True   # every path here is followed to its end before its id is returned

    def halt(self) -> None:
        self.sim_arm.set_position_target(self.q())
        self.step(int(0.05 / self.cell.timestep))

    def solve_remote(self, T_base_tcp: F64, seed: F64) -> F64:
        """No kinematics service in the rig: the same solver, locally."""
        r = self._ik.solve(T_base_tcp, seed)
        if not r.ok:
            raise MotionFailed("ik", f"{r.code.name}: {r.message}")
        return np.asarray(r.q, float)

    def acquire_lease(self) -> None:
        return None   # no bridge, no lease

    # -- hand ----------------------------------------------------------------------------------

    def open(self, width: float, speed: float) -> float:
        self.sim_arm.set_gripper(width, _MOVE_FORCE, speed)
        for _ in range(int(3.0 / self.cell.timestep)):
            self.step(1)
            if not self.sim_arm.gripper_moving() and abs(self.sim_arm.gripper_width() - width) < 0.001:
                break
        return self.sim_arm.gripper_width()

    def grasp(self, width: float, force: float, speed: float, eps: float) -> bool:
        self.sim_arm.set_gripper(0.0, force, speed)
        self.step(int(1.0 / self.cell.timestep))
        return abs(self.sim_arm.gripper_width() - width) <= eps

    def width(self) -> float:
        return self.sim_arm.gripper_width()

    def holding(self) -> bool:
        lo, hi = self.held_band
        return bool(lo <= self.sim_arm.gripper_width() <= hi)


class SimMotion(Motion):
    """The strategy's ``Motion`` on an arm of an in-process sim cell: its port is a
    :class:`SimArmPort` (``sim``), whose cell, arm, stepping and contact log it shows."""

    def __init__(self, cell: SimCell, world: WorldConfig, team: str) -> None:
        self.sim = SimArmPort(cell, world, team)
        super().__init__(self.sim, world)
        self.cell = cell
        self.team = team
        self.sim_arm = self.sim.sim_arm
        self.contacts = self.sim.contacts

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps, recording hand-block contacts."""
        self.sim.step(n)

    @property
    def label(self) -> str:
        """What the contacts recorded from now on are tagged with."""
        return self.sim.label

    @label.setter
    def label(self, value: str) -> None:
        self.sim.label = value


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
