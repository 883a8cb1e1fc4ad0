"""The MuJoCo physics core of the sim bridge: one challenge world, one seed, one or two Pandas.

:class:`SimCell` owns the ``MjModel`` / ``MjData`` built by :mod:`pickbus.world.mjcf` and steps it;
:class:`SimArm` is one robot's joint and gripper interface, in the units a real Panda speaks
(rad, rad/s, N m, m, N). No bus code here: the bus bridge sits on top.

Control model:
- Arm: 7 position servos (Menagerie gains, torque-limited to the Panda's limits) on gravity-
  compensated links. ``set_position_target`` writes their references; trajectory generation and
  velocity/acceleration/jerk limits are the caller's job.
- Gripper: a stiff position servo on the finger-split tendon whose force is clamped to
  ``force_limit``. The reference width moves toward the target at ``speed`` (default
  ``world.sim.gripper_speed``); once the fingers stall on an object, the reference runs on and the
  squeeze saturates at the force limit (force per finger on the object, N).
- Turntable: velocity actuator held at the layout's (possibly perturbed) speed.

Rendering is offscreen with ``mujoco.Renderer`` (``MUJOCO_GL=egl`` unless already set); renderers
are created once per image size and reused.
"""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from collections.abc import Mapping, Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from pickbus.errors import ConfigError  # noqa: E402
from pickbus.geometry import FloatArray  # noqa: E402
from pickbus.world.config import BlockKind, WorldConfig  # noqa: E402
from pickbus.world.layout import Layout, sample_layout  # noqa: E402
from pickbus.world.mjcf import (  # noqa: E402
    COLLISION_GROUP,
    CV_FROM_MJ_CAMERA,
    GRIPPER_CTRL_MAX,
    VISUAL_GROUP,
    ArmIndex,
    ModelIndex,
    build_model,
)

__all__ = ["BlockTruth", "CameraIntrinsics", "DepthArray", "SimArm", "SimCell"]

ImageArray = npt.NDArray[np.uint8]
#: (height, width) float32 depth image, m along the optical axis (NaN: no reading)
DepthArray = npt.NDArray[np.float32]
#: (fx, fy, cx, cy, width, height): px, OpenCV convention (pixel centres at integer coordinates).
CameraIntrinsics = tuple[float, float, float, float, int, int]

_GRIPPER_RAMP_CHUNK_S = 0.002  # s between updates of a moving gripper reference (smooth ramp)


@dataclass(frozen=True)
class BlockTruth:
    """Ground-truth pose of one block (world frame)."""

    block_id: int
    kind: BlockKind
    team: str | None  #: owning team of a static block, None for dynamic blocks
    pos: FloatArray  #: (3,) cube centre, m
    quat: FloatArray  #: (4,) orientation wxyz

    @property
    def T_world_block(self) -> FloatArray:
        """4x4 pose of the block in the world."""
        T = np.eye(4)
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, self.quat)
        T[:3, :3] = R.reshape(3, 3)
        T[:3, 3] = self.pos
        return T


def _finite(x: npt.ArrayLike, n: int, what: str) -> FloatArray:
    a = np.asarray(x, dtype=np.float64).reshape(-1)
    if a.shape != (n,):
        raise ConfigError(f"{what}: need {n} values, got {a.size}")
    if not np.isfinite(a).all():
        raise ConfigError(f"{what}: values must be finite, got {a.tolist()}")
    return a


def _run(adr: npt.ArrayLike) -> slice | npt.NDArray[np.int64]:
    """``adr`` as ``slice(a, a + n)`` when it is ``a, a + 1, ...``, else the index array itself."""
    a = np.asarray(adr, dtype=np.int64).reshape(-1)
    if a.size and bool(np.all(np.diff(a) == 1)):
        return slice(int(a[0]), int(a[0]) + int(a.size))
    return a


class SimArm:
    """One team's Panda inside a :class:`SimCell` (joint space in rad, gripper in m / N)."""

    def __init__(self, cell: SimCell, index: ArmIndex) -> None:
        self._cell = cell
        self._ix = index
        # a run of consecutive addresses as a slice: a view, not a gather (the control loop reads
        # these every step)
        self._qpos, self._dof = _run(index.qpos_adr), _run(index.dof_adr)
        self._ctrl, self._fingers = _run(index.actuator_ids), _run(index.finger_qpos_adr)
        pd = cell.world.panda
        self._lower = pd.lower
        self._upper = pd.upper
        self._gmin = pd.gripper.width_min
        self._gmax = pd.gripper.width_max
        self._fmax = pd.gripper.max_force
        self._grip_ref = self._gmax  #: current reference width, m
        self._grip_goal = self._gmax  #: target width, m
        self._grip_speed = cell.world.sim.gripper_speed  #: m/s
        self._grip_force = self._fmax  #: force limit per finger, N

    @property
    def team(self) -> str:
        """Team name."""
        return self._ix.team

    @property
    def index(self) -> ArmIndex:
        """Model ids of this arm."""
        return self._ix

    # -- joints

    def q(self) -> FloatArray:
        """(7,) joint positions, rad."""
        return np.array(self._cell.data.qpos[self._qpos])

    def dq(self) -> FloatArray:
        """(7,) joint velocities, rad/s."""
        return np.array(self._cell.data.qvel[self._dof])

    def tau(self) -> FloatArray:
        """(7,) joint torques the servos apply, N m (gravity compensation not included)."""
        return np.array(self._cell.data.qfrc_actuator[self._ix.dof_adr])

    def tau_ext(self) -> FloatArray:
        """(7,) external joint torque, N m: generalised force that contacts and applied forces
        exert on the arm joints (``qfrc_constraint + qfrc_applied``; joint-limit forces included).

        E.g. a 0.1 kg block held in the hand gives J^T [0, 0, -0.98 N] (its weight) at the TCP.
        """
        d = self._cell.data
        tau: FloatArray = d.qfrc_constraint[self._dof] + d.qfrc_applied[self._dof]
        return tau

    def position_target(self) -> FloatArray:
        """(7,) the references the joint servos are tracking, rad."""
        return np.array(self._cell.data.ctrl[self._ix.actuator_ids])

    def set_position_target(self, q: npt.ArrayLike) -> FloatArray:
        """Set the 7 joint servo references (rad), clipped to the joint limits; returns what was applied."""
        a = np.minimum(np.maximum(_finite(q, 7, "set_position_target"), self._lower), self._upper)  # np.clip
        self._cell.data.ctrl[self._ctrl] = a
        return a

    # -- gripper

    def gripper_width(self) -> float:
        """Measured opening, sum of both finger slides, m (0..0.08)."""
        q = self._cell.data.qpos[self._fingers]
        return float(q[0] + q[1])   # np.sum of the two, without its dispatch (the hand reads it every step)

    def gripper_speed(self) -> float:
        """Measured opening rate, m/s (negative while closing)."""
        return float(np.sum(self._cell.data.qvel[self._ix.finger_dof_adr]))

    def gripper_force(self) -> float:
        """Present squeeze per finger from the servo, N (>= 0; 0 while opening)."""
        f = float(self._cell.data.actuator_force[self._ix.gripper_actuator])
        return max(0.0, -f / 2)

    def gripper_target(self) -> tuple[float, float, float]:
        """(target width m, force limit N, speed m/s) of the last :meth:`set_gripper`."""
        return self._grip_goal, self._grip_force, self._grip_speed

    def gripper_moving(self) -> bool:
        """Whether the finger reference is still travelling toward the target."""
        return self._grip_ref != self._grip_goal

    def set_gripper(self, width_target: float, force_limit: float, speed: float | None = None) -> tuple[float, float]:
        """Drive the fingers toward ``width_target`` (m, total) with at most ``force_limit`` (N per finger).

        The reference starts at the measured width and moves at ``speed`` (m/s, default
        ``world.sim.gripper_speed``). Closing on a block with a target below its width makes the
        fingers stall on it and squeeze with ``force_limit``. Values are clipped to 0..0.08 m and
        0..max_force; returns the applied ``(width_target, force_limit)``.
        """
        w = float(np.clip(_finite([width_target], 1, "width_target")[0], self._gmin, self._gmax))
        f = float(np.clip(_finite([force_limit], 1, "force_limit")[0], 0.0, self._fmax))
        s = self._cell.world.sim.gripper_speed if speed is None else float(_finite([speed], 1, "speed")[0])
        if not s > 0:
            raise ConfigError(f"gripper speed must be positive, got {s}")
        self._grip_goal, self._grip_force, self._grip_speed = w, f, s
        self._grip_ref = float(np.clip(self.gripper_width(), self._gmin, self._gmax))
        m = self._cell.model
        m.actuator_forcerange[self._ix.gripper_actuator] = [-2 * f, 2 * f]  # tendon force = 2 x finger force
        self._write_gripper_ctrl()
        return w, f

    def _advance_gripper(self, dt: float) -> None:
        step = self._grip_speed * dt
        delta = self._grip_goal - self._grip_ref
        self._grip_ref = self._grip_goal if abs(delta) <= step else self._grip_ref + math.copysign(step, delta)
        self._write_gripper_ctrl()

    def _write_gripper_ctrl(self) -> None:
        self._cell.data.ctrl[self._ix.gripper_actuator] = self._grip_ref / self._gmax * GRIPPER_CTRL_MAX

    # -- frames and camera

    def hand_pose_world(self) -> FloatArray:
        """4x4 pose of the TCP site in the world."""
        return self._cell.hand_pose_world(self.team)

    @property
    def T_ee_camera(self) -> FloatArray:
        """4x4 camera optical frame in the TCP frame, as mounted (perturbation included)."""
        return np.array(self._cell.layout.T_ee_camera[self.team])


class SimCell:
    """MuJoCo model and data of one challenge world for one seed and set of teams."""

    def __init__(
        self,
        world: WorldConfig,
        seed: int,
        teams: Sequence[str] = ("blue",),
        camera: bool = True,
        perturb: bool = False,
        timestep: float | None = None,
    ) -> None:
        """Build and initialise the cell.

        Args:
          world: the world config.
          seed: layout seed (blocks and, if ``perturb``, the perturbation).
          teams: which robots to build ("red", "blue").
          camera: build the eye-in-hand cameras.
          perturb: apply the world's perturbation (hidden truth, see :class:`~pickbus.world.layout.Layout`).
          timestep: physics step in s (default ``world.sim.timestep``, 0.002).

        Arms start at the neutral pose (position and servo references) with the gripper open;
        blocks at their layout poses; the turntable (and its blocks) already turning at speed.
        """
        self.world = world
        self.seed = seed
        self.teams = tuple(teams)
        self.layout: Layout = sample_layout(world, seed, perturb=perturb)
        self.model, self.index = build_model(world, self.layout, self.teams, camera=camera, timestep=timestep)
        self.model_index: ModelIndex = self.index
        self.data = mujoco.MjData(self.model)
        self._contacts = 0   # contacts summed over steps (physics_parts)
        self._arms = {t: SimArm(self, self.index.arms[t]) for t in self.teams}
        self._robot_body = {int(b): str(self.model.body(int(b)).name) for a in self._arms.values()
                            for b in a.index.body_ids}  #: body id -> name, every arm body (contacts)
        self._block_of_geom = {int(g): i for i, g in enumerate(self.index.block_geom)}  #: geom -> block id
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        self._eye_option = mujoco.MjvOption()
        if world.sim.eye_low_poly_arms:
            self._eye_option.geomgroup[VISUAL_GROUP] = 0
            self._eye_option.geomgroup[COLLISION_GROUP] = 1
        self._kinematics_stale = False
        self._ramp_chunk = max(1, round(_GRIPPER_RAMP_CHUNK_S / self.model.opt.timestep))
        self._init_state()

    def _init_state(self) -> None:
        m, d, ix = self.model, self.data, self.index
        mujoco.mj_resetData(m, d)
        q0 = self.world.panda.q_neutral
        for arm in self._arms.values():
            a = arm.index
            d.qpos[a.qpos_adr] = q0
            d.ctrl[a.actuator_ids] = q0
            d.qpos[a.finger_qpos_adr] = self.world.panda.gripper.width_max / 2
            arm.set_gripper(self.world.panda.gripper.width_max, self.world.panda.gripper.max_force)
        omega = self.layout.turntable_speed
        d.ctrl[ix.turntable_actuator] = omega
        d.qvel[ix.turntable_dof_adr] = omega
        c = self.layout.turntable_centre
        for place in self.layout.blocks:
            adr, dof = ix.block_qpos_adr[place.block_id], ix.block_dof_adr[place.block_id]
            d.qpos[adr:adr + 3] = place.pos
            d.qpos[adr + 3:adr + 7] = place.quat
            if place.support == "turntable":  # move with the disk: v = omega z x r, angular omega z
                r = place.pos - c
                d.qvel[dof:dof + 3] = [-omega * r[1], omega * r[0], 0.0]
                d.qvel[dof + 5] = omega
        mujoco.mj_forward(m, d)

    # -- time

    @property
    def time(self) -> float:
        """Simulated time since start, s."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        """Physics step, s."""
        return float(self.model.opt.timestep)

    #: MuJoCo's stage timers reported by :meth:`physics_parts` (its own ``mjData.timer``)
    PHYSICS_PARTS = {"collision_s": "mjTIMER_POS_COLLISION", "make_s": "mjTIMER_POS_MAKE",
                     "solver_s": "mjTIMER_CONSTRAINT", "step_s": "mjTIMER_STEP"}

    def physics_parts(self) -> dict[str, float]:
        """Seconds MuJoCo spent so far per stage (collision, making the constraints, the solver, the
        whole step), from its own timers, plus ``contacts_mean`` (contacts per step)."""
        d = self.data
        out = {k: float(d.timer[int(getattr(mujoco.mjtTimer, name))].duration) for k, name in self.PHYSICS_PARTS.items()}
        n = int(d.timer[int(mujoco.mjtTimer.mjTIMER_STEP)].number)
        out["contacts_mean"] = self._contacts / n if n else 0.0
        return out

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps (``n * timestep`` s of sim time)."""
        if n < 0:
            raise ConfigError(f"step count must be >= 0, got {n}")
        m, d = self.model, self.data
        moving = [a for a in self._arms.values() if a.gripper_moving()]
        if not moving:
            if n > 0:
                mujoco.mj_step(m, d, nstep=n)
        else:
            left = n
            while left > 0:
                k = min(left, self._ramp_chunk)
                for a in moving:
                    a._advance_gripper(k * m.opt.timestep)
                mujoco.mj_step(m, d, nstep=k)
                left -= k
        self._kinematics_stale = n > 0
        self._contacts += int(d.ncon) * n

    def forward(self) -> None:
        """Recompute all derived quantities (``mj_forward``); call after editing ``data`` directly.

        Under island sleeping (``world.sim.sleep``) it wakes every body too: MuJoCo keeps a sleeping
        body where it slept, so a block moved by hand would otherwise hang where it was put. (A
        forward pass with sleeping disabled marks every tree awake; they fall asleep again at rest.)
        """
        m = self.model
        flag = int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        sleeping = bool(m.opt.enableflags & flag)
        if sleeping:
            m.opt.enableflags &= ~flag
        try:
            mujoco.mj_forward(m, self.data)
        finally:
            if sleeping:
                m.opt.enableflags |= flag
        self._kinematics_stale = False

    def _fresh_kinematics(self) -> None:
        """Bring body, site and camera poses in line with qpos (mj_step leaves them one step old)."""
        if self._kinematics_stale:
            mujoco.mj_kinematics(self.model, self.data)
            mujoco.mj_camlight(self.model, self.data)
            self._kinematics_stale = False

    # -- arms

    def arm(self, team: str) -> SimArm:
        """The arm of ``team``."""
        if team not in self._arms:
            raise ConfigError(f"no arm for team {team!r}; this cell has: {', '.join(self._arms)}")
        return self._arms[team]

    def hand_pose_world(self, team: str) -> FloatArray:
        """4x4 pose of ``team``'s TCP site in the world."""
        site = self.arm(team).index.tcp_site
        self._fresh_kinematics()
        T = np.eye(4)
        T[:3, :3] = self.data.site_xmat[site].reshape(3, 3)
        T[:3, 3] = self.data.site_xpos[site]
        return T

    # -- truth

    def truth(self) -> list[BlockTruth]:
        """Ground-truth poses of every block, in block-id order."""
        out: list[BlockTruth] = []
        q = self.data.qpos
        for spec in self.world.block_specs:
            adr = self.index.block_qpos_adr[spec.block_id]
            quat = np.array(q[adr + 3:adr + 7])
            out.append(BlockTruth(spec.block_id, spec.kind, spec.team, np.array(q[adr:adr + 3]),
                                  quat / np.linalg.norm(quat)))
        return out

    def pose_scene(self, blocks: Mapping[int, tuple[npt.ArrayLike, npt.ArrayLike]], turntable_rad: float,
                   arms: Mapping[str, tuple[npt.ArrayLike, float]]) -> None:
        """Place the scene as given, with no physics (to draw it: :mod:`bridge.sim.scene`).

        blocks: block id -> (position (3,) m, quaternion (4,) wxyz) of T_world_block; the turntable
        at ``turntable_rad``; arms: team -> (7 joint angles rad, gripper width m). Others stay put.
        """
        d, ix = self.data, self.index
        for bid, (pos, quat) in blocks.items():
            adr = ix.block_qpos_adr[bid]
            d.qpos[adr:adr + 3] = pos
            d.qpos[adr + 3:adr + 7] = quat
        d.qpos[ix.turntable_qpos_adr] = turntable_rad
        for team, (q, width) in arms.items():
            if team in self._arms:
                a = self._arms[team].index
                d.qpos[a.qpos_adr] = q
                d.qpos[a.finger_qpos_adr] = width / 2
        self._kinematics_stale = True

    def robot_contacts(self, max_dist: float = 1e-4) -> dict[int, list[str]]:
        """Block id -> sorted names of the robot bodies touching it now (``"blue/left_finger"``).

        From MuJoCo's contacts of the last step: a contact between a block's geom and any geom of an
        arm's bodies (link0 .. fingers) whose distance is at most ``max_dist`` (m; contacts inside
        the collision margin but apart are not touching)."""
        m, d = self.model, self.data
        out: dict[int, set[str]] = {}
        for k in range(int(d.ncon)):
            c = d.contact[k]
            if float(c.dist) > max_dist:
                continue
            g1, g2 = int(c.geom1), int(c.geom2)
            for ga, gb in ((g1, g2), (g2, g1)):
                blk = self._block_of_geom.get(ga)
                if blk is None:
                    continue
                body = self._robot_body.get(int(m.geom_bodyid[gb]))
                if body is not None:
                    out.setdefault(blk, set()).add(body)
        return {b: sorted(v) for b, v in out.items()}

    def turntable_angle(self) -> float:
        """Turntable angle since start, rad (CCW positive, unwrapped)."""
        return float(self.data.qpos[self.index.turntable_qpos_adr])

    def turntable_speed(self) -> float:
        """Measured turntable angular speed, rad/s."""
        return float(self.data.qvel[self.index.turntable_dof_adr])

    # -- camera

    def camera_intrinsics(self, team: str) -> CameraIntrinsics:
        """(fx, fy, cx, cy, width, height) of ``team``'s eye-in-hand camera, matching :meth:`render_camera`."""
        cam = self._camera_id(team)
        w, h = self.world.camera.width, self.world.camera.height
        f = h / 2 / math.tan(math.radians(float(self.model.cam_fovy[cam])) / 2)
        return (f, f, (w - 1) / 2, (h - 1) / 2, w, h)

    def T_ee_camera(self, team: str) -> FloatArray:
        """4x4 camera optical frame (OpenCV) in ``team``'s TCP frame as mounted (after perturbation)."""
        return np.array(self.layout.T_ee_camera[self.arm(team).team])

    def T_world_camera(self, team: str) -> FloatArray:
        """4x4 pose of ``team``'s camera optical frame (OpenCV: x right, y down, z forward) in the world."""
        cam = self._camera_id(team)
        self._fresh_kinematics()
        T = np.eye(4)
        T[:3, :3] = self.data.cam_xmat[cam].reshape(3, 3)
        T[:3, 3] = self.data.cam_xpos[cam]
        return T @ CV_FROM_MJ_CAMERA

    def _camera_id(self, team: str) -> int:
        cam = self.arm(team).index.camera
        if cam < 0:
            raise ConfigError("this cell was built with camera=False")
        return cam

    def _renderer(self, width: int, height: int) -> mujoco.Renderer:
        key = (width, height)
        r = self._renderers.get(key)
        if r is None:
            g = self.model.vis.global_
            if width > g.offwidth or height > g.offheight:
                raise ConfigError(f"render size {width}x{height} exceeds the offscreen buffer {g.offwidth}x{g.offheight}")
            try:
                r = mujoco.Renderer(self.model, height=height, width=width)
            except mujoco.FatalError as e:
                raise ConfigError(
                    f"offscreen rendering unavailable ({e}); set MUJOCO_GL=egl (or osmesa) in the environment, "
                    f"or import bridge.sim.physics before mujoco (MUJOCO_GL is now {os.environ.get('MUJOCO_GL')!r})"
                ) from e
            for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                         mujoco.mjtRndFlag.mjRND_SKYBOX):
                r.scene.flags[flag] = 0
            self._renderers[key] = r
        return r

    def _render(self, camera: int, width: int, height: int, option: mujoco.MjvOption | None = None) -> ImageArray:
        self._fresh_kinematics()
        r = self._renderer(width, height)
        r.update_scene(self.data, camera=camera, scene_option=option)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            r.scene.flags[flag] = 0
        return np.asarray(r.render())

    def render_camera(self, team: str) -> ImageArray:
        """(height, width, 3) uint8 RGB image of ``team``'s eye-in-hand camera (448 x 800 by default).

        With ``world.sim.eye_low_poly_arms`` the arms are drawn with their collision meshes (the
        camera cannot see its own arm; the far robot looks coarser) for a ~5x faster render.
        """
        return self._render(self._camera_id(team), self.world.camera.width, self.world.camera.height,
                            self._eye_option)

    def render_overview(self, width: int | None = None, height: int | None = None) -> ImageArray:
        """(height, width, 3) uint8 RGB image of the fixed overview camera (default size from the world);
        with ``world.sim.overview_low_poly_arms`` the arms drawn with their collision meshes (about
        half the render time)."""
        ov = self.world.overview_camera
        return self._render(self.index.overview_camera, width or ov.width, height or ov.height,
                            self._eye_option if self.world.sim.overview_low_poly_arms else None)

    def mid_camera_intrinsics(self) -> CameraIntrinsics:
        """(fx, fy, cx, cy, width, height) of the fixed middle camera (``world.mid_camera``), matching
        :meth:`render_mid`."""
        m = self.world.mid_camera
        f = m.height / 2 / math.tan(math.radians(float(self.model.cam_fovy[self.index.mid_camera])) / 2)
        return (f, f, (m.width - 1) / 2, (m.height - 1) / 2, m.width, m.height)

    def T_world_mid_camera(self) -> FloatArray:
        """4x4 pose of the middle camera's optical frame (OpenCV: x right, y down, z forward) in the
        world, as built (``world.T_world_mid_camera``)."""
        cam = self.index.mid_camera
        self._fresh_kinematics()
        T = np.eye(4)
        T[:3, :3] = self.data.cam_xmat[cam].reshape(3, 3)
        T[:3, 3] = self.data.cam_xpos[cam]
        return T @ CV_FROM_MJ_CAMERA

    def render_mid(self, rgb: bool = True, depth: bool = True) -> tuple[ImageArray | None, DepthArray | None]:
        """The fixed middle camera's frame: ``(rgb, depth)``, each None unless asked for.

        rgb: (height, width, 3) uint8 RGB (480 x 640 by default). depth: (height, width) float32, m
        along the optical axis (the z of the point in the camera's optical frame, as a depth sensor
        gives it), NaN outside ``world.mid_camera.depth_range`` (nearer than the sensor's minimum,
        beyond its far clip, or nothing there). One scene update serves both renders; the arms are
        drawn as the eye cameras draw them (``world.sim.eye_low_poly_arms``).
        """
        m = self.world.mid_camera
        if not (rgb or depth):
            return None, None
        self._fresh_kinematics()
        r = self._renderer(m.width, m.height)
        r.update_scene(self.data, camera=self.index.mid_camera, scene_option=self._eye_option)
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION):
            r.scene.flags[flag] = 0
        image = np.asarray(r.render()) if rgb else None
        z: DepthArray | None = None
        if depth:
            r.enable_depth_rendering()
            try:
                raw = np.asarray(r.render(), dtype=np.float32)
            finally:
                r.disable_depth_rendering()
            lo, hi = m.depth_range
            z = np.where((raw >= lo) & (raw <= hi), raw, np.float32(np.nan)).astype(np.float32)
        return image, z

    def close(self) -> None:
        """Free the renderers (the cell stays usable; renderers are re-created on demand)."""
        for r in self._renderers.values():
            r.close()
        self._renderers.clear()

    def __enter__(self) -> SimCell:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
