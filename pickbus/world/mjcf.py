"""Build the MuJoCo model of the challenge arena from a world config and a seeded layout.

:func:`build_model` assembles, with ``mujoco.MjSpec``: the floor, lights (no shadows), each team's
table with its static and goal platforms, the turntable (hinge + velocity actuator) on a pedestal,
the 16 free-joint cubes with per-face AprilTag cube textures, one Menagerie Panda per requested
team (prefix ``"<team>/"``) at its base pose with a TCP site and an eye-in-hand camera, a fixed
overview camera, and the fixed middle camera ``"mid"`` (``world.mid_camera``; a camera only: the
course's post it stands on is not modelled, so no other camera's image changes). Everything the
simulator needs to address is returned in a :class:`ModelIndex`.

Panda adaptations (Menagerie ``panda.xml`` is otherwise unchanged): gravity compensation on every
arm body (as the Franka controller compensates gravity internally); joint actuator ctrl and force
ranges from the world config; the finger-split tendon actuator keeps Menagerie's 0..255 ctrl
mapping (255 = 0.04 m per finger) but gets a stiff, force-limited servo (``sim.gripper_kp``,
``sim.gripper_kv``) so a closing hand stalls on a cube at its force limit; fingers and cubes use
``sim.contact_condim`` with the block friction.
"""

from __future__ import annotations

import math
import sys
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
import numpy.typing as npt

from pickbus.assets import panda_model_dir
from pickbus.errors import ConfigError
from pickbus.geometry import FloatArray
from pickbus.world import config as world_config
from pickbus.world import layout as world_layout
from pickbus.world import sections as world_sections
from pickbus.world import tags as world_tags
from pickbus.world.config import TEAMS, WorldConfig
from pickbus.world.layout import Layout
from pickbus.world.model_cache import cached_model, model_key
from pickbus.world.tags import block_texture_paths

__all__ = [
    "ArmIndex",
    "ModelIndex",
    "build_model",
    "build_spec",
    "GRIPPER_CTRL_MAX",
    "FINGER_TRAVEL",
    "CV_FROM_MJ_CAMERA",
    "VISUAL_GROUP",
    "COLLISION_GROUP",
]

IntArray = npt.NDArray[np.int64]

#: Menagerie's gripper actuator: ctrl 0..255 maps to 0..0.04 m opening per finger.
GRIPPER_CTRL_MAX = 255.0
FINGER_TRAVEL = 0.04
#: Geom groups of Menagerie's Panda: visual meshes and (low-poly) collision meshes.
VISUAL_GROUP = 2
COLLISION_GROUP = 3
#: T_mjcam_cvcam = T_cvcam_mjcam: MuJoCo cameras look along -z with +y up; OpenCV along +z, y down.
CV_FROM_MJ_CAMERA = np.diag([1.0, -1.0, -1.0, 1.0])

_ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
_ARM_ACTUATORS = tuple(f"actuator{i}" for i in range(1, 8))
_GEOM = mujoco.mjtGeom
_FLOOR_DROP = 0.001  # m


@dataclass(frozen=True)
class ArmIndex:
    """Ids and addresses of one team's Panda in the compiled model."""

    team: str
    prefix: str  #: name prefix, "<team>/"
    qpos_adr: IntArray  #: (7,) qpos addresses of joint1..joint7
    dof_adr: IntArray  #: (7,) dof (qvel) addresses of joint1..joint7
    actuator_ids: IntArray  #: (7,) position actuators of joint1..joint7
    gripper_actuator: int  #: tendon actuator of both fingers (ctrl 0..255)
    finger_qpos_adr: IntArray  #: (2,) qpos of finger_joint1, finger_joint2 (m each, 0..0.04)
    finger_dof_adr: IntArray  #: (2,)
    base_body: int  #: panda_link0
    hand_body: int
    body_ids: IntArray  #: every body of this arm (link0..fingers)
    tcp_site: int  #: site at the TCP (0.1034 m past the flange, hand orientation)
    camera: int  #: eye-in-hand camera id, -1 if built without cameras


@dataclass(frozen=True)
class ModelIndex:
    """Everything the simulator addresses, by id (block arrays are indexed by block id)."""

    arms: Mapping[str, ArmIndex]
    block_body: IntArray  #: (16,)
    block_geom: IntArray  #: (16,)
    block_qpos_adr: IntArray  #: (16,) start of each free joint's 7 qpos (pos xyz, quat wxyz)
    block_dof_adr: IntArray  #: (16,) start of each free joint's 6 dofs
    turntable_body: int
    turntable_geom: int
    turntable_qpos_adr: int  #: hinge angle, rad, CCW positive
    turntable_dof_adr: int
    turntable_actuator: int  #: velocity actuator, ctrl in rad/s
    platform_geoms: Mapping[str, int]  #: platform name -> geom of its top box
    overview_camera: int
    mid_camera: int  #: the fixed middle camera ("mid", world.mid_camera)


def _quat_from_matrix(R: FloatArray) -> list[float]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return [float(v) for v in q]


def _look_at_quat(pos: Sequence[float], target: Sequence[float]) -> list[float]:
    """Quaternion of a MuJoCo camera at ``pos`` looking at ``target`` with world z up in the image."""
    back = np.asarray(pos, dtype=float) - np.asarray(target, dtype=float)
    z = back / np.linalg.norm(back)
    up = np.array([0.0, 0.0, 1.0]) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    return _quat_from_matrix(np.stack([x, np.cross(z, x), z], axis=1))


def _rgba(rgb: Sequence[float], a: float = 1.0) -> list[float]:
    return [float(rgb[0]), float(rgb[1]), float(rgb[2]), a]


def build_spec(
    world: WorldConfig, layout: Layout, teams: Sequence[str] = ("blue",), camera: bool = True,
    timestep: float | None = None,
) -> mujoco.MjSpec:
    """The arena as an (uncompiled) ``MjSpec``; see :func:`build_model`."""
    for t in teams:
        if t not in TEAMS:
            raise ConfigError(f"unknown team {t!r}; valid teams: {', '.join(TEAMS)}")
    if len(set(teams)) != len(teams):
        raise ConfigError(f"teams listed twice: {list(teams)}")
    sim = world.sim
    spec = mujoco.MjSpec()
    spec.modelname = "pickbus_challenge"
    spec.compiler.degree = False
    opt = spec.option
    opt.timestep = float(timestep if timestep is not None else sim.timestep)
    if not opt.timestep > 0:
        raise ConfigError(f"timestep must be positive, got {opt.timestep}")
    opt.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if sim.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    opt.impratio = sim.impratio
    if sim.sleep:
        opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    vis = spec.visual
    vis.global_.offwidth = max(world.camera.width, world.overview_camera.width, world.mid_camera.width, 1920)
    vis.global_.offheight = max(world.camera.height, world.overview_camera.height, world.mid_camera.height, 1080)
    vis.quality.shadowsize = 0
    vis.quality.offsamples = world.sim.render_samples
    vis.headlight.ambient = [0.35, 0.35, 0.35]
    vis.headlight.diffuse = [0.35, 0.35, 0.35]
    vis.headlight.specular = [0.0, 0.0, 0.0]

    _add_static_world(spec, world, layout)
    _add_turntable(spec, world, layout)
    _add_blocks(spec, world, layout)
    for t in teams:
        _add_arm(spec, world, layout, t, camera)
    ov = world.overview_camera
    spec.worldbody.add_camera(name="overview", pos=list(ov.pos), quat=_look_at_quat(ov.pos, ov.lookat),
                              fovy=ov.fovy_deg)
    T_mid = world.T_world_mid_camera @ CV_FROM_MJ_CAMERA  # MuJoCo looks along -z, +y up in the image
    spec.worldbody.add_camera(name="mid", pos=[float(v) for v in T_mid[:3, 3]], quat=_quat_from_matrix(T_mid[:3, :3]),
                              fovy=world.mid_camera_fovy_deg)
    return spec


def build_model(
    world: WorldConfig, layout: Layout, teams: Sequence[str] = ("blue",), camera: bool = True,
    timestep: float | None = None,
) -> tuple[mujoco.MjModel, ModelIndex]:
    """Compile the arena for ``layout`` with one Panda per team in ``teams``.

    ``camera`` adds the eye-in-hand cameras; ``timestep`` (s) overrides ``world.sim.timestep``.
    The blocks' free joints start at their layout poses (``model.qpos0``); arms at qpos 0 (the
    simulator sets the neutral pose). A model compiled before from the same inputs is read back from
    the disk instead (:mod:`pickbus.world.model_cache`): the same model, without 0.85 s of compiling.
    """
    def build() -> mujoco.MjModel:
        return build_spec(world, layout, teams, camera, timestep).compile()

    try:
        key = model_key((world, layout, tuple(teams), camera, timestep), _files_read(world, layout),
                        _BUILD_SOURCES)
    except (TypeError, OSError):   # a config it cannot name exactly: compile, uncached
        model = build()
    else:
        model = cached_model(key, build)
    return model, _index(model, world, teams, camera)


#: the modules whose code decides the compiled model (their bytes are part of its cache key)
_BUILD_SOURCES = tuple(Path(m.__file__) for m in (sys.modules[__name__], world_config, world_layout, world_tags,
                                                 world_sections) if m.__file__)


def _files_read(world: WorldConfig, layout: Layout) -> list[Path]:
    """Every file the compile opens: the Menagerie Panda (its XML and meshes) and the block textures."""
    panda = [f for f in panda_model_dir().rglob("*") if f.is_file()]
    return panda + [t for b in layout.blocks for t in block_texture_paths(world, b.block_id)]


# ----------------------------------------------------------------------------- static scenery


def _add_static_world(spec: mujoco.MjSpec, world: WorldConfig, layout: Layout) -> None:
    wb = spec.worldbody
    spec.add_material(name="floor_mat", rgba=[0.55, 0.57, 0.6, 1.0], specular=0.0, shininess=0.0)
    spec.add_material(name="table_mat", rgba=[0.45, 0.33, 0.22, 1.0], specular=0.0, shininess=0.0)
    spec.add_material(name="platform_mat", rgba=[0.25, 0.25, 0.28, 1.0], specular=0.0, shininess=0.0)
    spec.add_material(name="goal_mat", rgba=[0.2, 0.45, 0.25, 1.0], specular=0.0, shininess=0.0)
    # The table tops are at z = 0 as the floor is: the floor plane sits 1 mm lower so they win the depth test.
    wb.add_geom(name="floor", type=_GEOM.mjGEOM_PLANE, size=[4.0, 4.0, 0.05], pos=[0, 0, world.floor_z - _FLOOR_DROP],
                material="floor_mat")
    wb.add_light(name="sun", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, pos=[0.3, 0.0, 3.0],
                 dir=[-0.2, 0.0, -1.0], diffuse=[0.6, 0.6, 0.6], specular=[0.0, 0.0, 0.0],
                 ambient=[0.1, 0.1, 0.1], castshadow=False)
    tb = world.table
    for t in TEAMS:
        base = world.teams[t].base_pos
        wb.add_geom(name=f"{t}/table", type=_GEOM.mjGEOM_BOX, material="table_mat",
                    size=[tb.size[0] / 2, tb.size[1] / 2, tb.size[2] / 2],
                    pos=[base[0], base[1], tb.top_z - tb.size[2] / 2])
    for name, plat in layout.platforms.items():
        h = plat.centre[2] - tb.top_z
        if not h > 0:
            raise ConfigError(f"platform {name}: top z {plat.centre[2]} must be above the table top {tb.top_z}")
        wb.add_geom(name=f"{name}_platform", type=_GEOM.mjGEOM_BOX,
                    material="goal_mat" if plat.role == "goal" else "platform_mat",
                    size=[plat.size[0] / 2, plat.size[1] / 2, h / 2],
                    pos=[plat.centre[0], plat.centre[1], plat.centre[2] - h / 2],
                    friction=[world.blocks.friction, world.sim.torsional_friction, world.sim.rolling_friction])


def _add_turntable(spec: mujoco.MjSpec, world: WorldConfig, layout: Layout) -> None:
    tt = world.turntable
    c = layout.turntable_centre
    half = tt.thickness / 2
    spec.add_material(name="turntable_mat", rgba=[0.85, 0.85, 0.85, 1.0], specular=0.0, shininess=0.0)
    spec.add_material(name="marker_mat", rgba=[0.8, 0.1, 0.1, 1.0], specular=0.0, shininess=0.0)
    ped_top = c[2] - tt.thickness
    spec.worldbody.add_geom(name="turntable_pedestal", type=_GEOM.mjGEOM_CYLINDER, material="platform_mat",
                            size=[0.06, (ped_top - world.floor_z) / 2, 0],
                            pos=[c[0], c[1], (ped_top + world.floor_z) / 2])
    body = spec.worldbody.add_body(name="turntable", pos=[c[0], c[1], c[2] - half])
    body.add_joint(name="turntable_hinge", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], damping=0.0,
                   armature=0.0)
    body.add_geom(name="turntable_disk", type=_GEOM.mjGEOM_CYLINDER, size=[tt.radius, half, 0],
                  mass=world.sim.turntable_mass, material="turntable_mat",
                  friction=[world.blocks.friction, world.sim.torsional_friction, world.sim.rolling_friction])
    # a visual stripe along the disk's +x axis so the rotation shows
    body.add_geom(name="turntable_marker", type=_GEOM.mjGEOM_BOX, size=[tt.radius * 0.45, 0.006, 0.0005],
                  pos=[tt.radius * 0.5, 0, half], contype=0, conaffinity=0, material="marker_mat")
    act = spec.add_actuator(name="turntable_motor", target="turntable_hinge",
                            trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.set_to_velocity(kv=world.sim.turntable_kv)


def _add_blocks(spec: mujoco.MjSpec, world: WorldConfig, layout: Layout) -> None:
    b = world.blocks
    h = b.edge / 2
    for place in layout.blocks:
        bid = place.block_id
        files = [str(p) for p in block_texture_paths(world, bid)]
        spec.add_texture(name=f"block_{bid}_tex", type=mujoco.mjtTexture.mjTEXTURE_CUBE, cubefiles=files)
        mat = spec.add_material(name=f"block_{bid}_mat", specular=0.0, shininess=0.0, reflectance=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = f"block_{bid}_tex"
        body = spec.worldbody.add_body(name=f"block_{bid}", pos=[float(v) for v in place.pos],
                                       quat=[float(v) for v in place.quat])
        body.add_freejoint(name=f"block_{bid}_free")
        body.add_geom(name=f"block_{bid}_geom", type=_GEOM.mjGEOM_BOX, size=[h, h, h], mass=b.mass,
                      material=f"block_{bid}_mat", condim=world.sim.contact_condim,
                      friction=[b.friction, world.sim.torsional_friction, world.sim.rolling_friction],
                      solref=list(world.sim.contact_solref), solimp=[*world.sim.contact_solimp, 0.5, 2.0])


# ----------------------------------------------------------------------------- Panda


def _panda_spec(world: WorldConfig, layout: Layout, team: str, camera: bool) -> mujoco.MjSpec:
    p = mujoco.MjSpec.from_file(str(panda_model_dir() / "panda.xml"))
    for light in list(p.lights):
        p.delete(light)
    for key in list(p.keys):
        p.delete(key)
    p.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    p.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC if world.sim.cone == "elliptic" else mujoco.mjtCone.mjCONE_PYRAMIDAL
    p.option.impratio = world.sim.impratio
    pd = world.panda
    for body in p.bodies:
        if body.name != "world":
            body.gravcomp = 1.0
    for i, name in enumerate(_ARM_ACTUATORS):
        a = p.actuator(name)
        a.ctrlrange = [pd.joint_lower[i], pd.joint_upper[i]]
        a.forcerange = [-pd.torque_limit[i], pd.torque_limit[i]]
        p.joint(_ARM_JOINTS[i]).range = [pd.joint_lower[i], pd.joint_upper[i]]
    sim = world.sim
    grip = p.actuator("actuator8")
    grip.gainprm[0] = sim.gripper_kp * FINGER_TRAVEL / GRIPPER_CTRL_MAX
    grip.biasprm[0:3] = [0.0, -sim.gripper_kp, -sim.gripper_kv]
    grip.forcerange = [-2 * pd.gripper.max_force, 2 * pd.gripper.max_force]
    for g in p.geoms:
        if g.group == COLLISION_GROUP:  # drawn only by low-poly eye-camera renders: Panda white
            g.rgba = [0.92, 0.92, 0.92, 1.0]
    friction = [world.blocks.friction, sim.torsional_friction, sim.rolling_friction]
    for fname in ("left_finger", "right_finger"):
        for g in p.body(fname).geoms:
            if g.contype != 0 or g.conaffinity != 0:
                g.condim = sim.contact_condim
                g.friction = friction
                g.solref = list(sim.contact_solref)
                g.solimp = [*sim.contact_solimp, 0.5, 2.0]
    hand = p.body("hand")
    hand.add_site(name="tcp", pos=[0, 0, pd.tcp_offset], size=[0.005, 0, 0], rgba=[1, 0, 0, 0.0], group=4)
    if camera:
        T_hand_tcp = np.eye(4)
        T_hand_tcp[2, 3] = pd.tcp_offset
        T = T_hand_tcp @ layout.T_ee_camera[team] @ CV_FROM_MJ_CAMERA
        hand.add_camera(name="eye", pos=[float(v) for v in T[:3, 3]], quat=_quat_from_matrix(T[:3, :3]),
                        fovy=world.camera_fovy_deg)
    return p


def _add_arm(spec: mujoco.MjSpec, world: WorldConfig, layout: Layout, team: str, camera: bool) -> None:
    robot = world.robot(team)
    yaw = robot.base_yaw
    frame = spec.worldbody.add_frame(name=f"{team}_base", pos=[float(v) for v in robot.base_pos_world],
                                     quat=[math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    spec.attach(_panda_spec(world, layout, team, camera), prefix=f"{team}/", frame=frame)


# ----------------------------------------------------------------------------- index


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    i = int(mujoco.mj_name2id(model, obj, name))
    if i < 0:
        raise ConfigError(f"model has no {obj.name} named {name!r}")
    return i


def _index(model: mujoco.MjModel, world: WorldConfig, teams: Sequence[str], camera: bool) -> ModelIndex:
    O = mujoco.mjtObj
    arms: dict[str, ArmIndex] = {}
    for t in teams:
        pre = f"{t}/"
        joints = [_id(model, O.mjOBJ_JOINT, pre + j) for j in _ARM_JOINTS]
        fingers = [_id(model, O.mjOBJ_JOINT, pre + f"finger_joint{k}") for k in (1, 2)]
        base = _id(model, O.mjOBJ_BODY, pre + "link0")
        bodies = [b for b in range(model.nbody) if model.body(b).name.startswith(pre)]
        arms[t] = ArmIndex(
            team=t,
            prefix=pre,
            qpos_adr=np.array([model.jnt_qposadr[j] for j in joints], dtype=np.int64),
            dof_adr=np.array([model.jnt_dofadr[j] for j in joints], dtype=np.int64),
            actuator_ids=np.array([_id(model, O.mjOBJ_ACTUATOR, pre + a) for a in _ARM_ACTUATORS], dtype=np.int64),
            gripper_actuator=_id(model, O.mjOBJ_ACTUATOR, pre + "actuator8"),
            finger_qpos_adr=np.array([model.jnt_qposadr[j] for j in fingers], dtype=np.int64),
            finger_dof_adr=np.array([model.jnt_dofadr[j] for j in fingers], dtype=np.int64),
            base_body=base,
            hand_body=_id(model, O.mjOBJ_BODY, pre + "hand"),
            body_ids=np.array(bodies, dtype=np.int64),
            tcp_site=_id(model, O.mjOBJ_SITE, pre + "tcp"),
            camera=_id(model, O.mjOBJ_CAMERA, pre + "eye") if camera else -1,
        )
    n = len(world.block_specs)
    bodies = [_id(model, O.mjOBJ_BODY, f"block_{i}") for i in range(n)]
    free = [_id(model, O.mjOBJ_JOINT, f"block_{i}_free") for i in range(n)]
    hinge = _id(model, O.mjOBJ_JOINT, "turntable_hinge")
    return ModelIndex(
        arms=types.MappingProxyType(arms),
        block_body=np.array(bodies, dtype=np.int64),
        block_geom=np.array([_id(model, O.mjOBJ_GEOM, f"block_{i}_geom") for i in range(n)], dtype=np.int64),
        block_qpos_adr=np.array([model.jnt_qposadr[j] for j in free], dtype=np.int64),
        block_dof_adr=np.array([model.jnt_dofadr[j] for j in free], dtype=np.int64),
        turntable_body=_id(model, O.mjOBJ_BODY, "turntable"),
        turntable_geom=_id(model, O.mjOBJ_GEOM, "turntable_disk"),
        turntable_qpos_adr=int(model.jnt_qposadr[hinge]),
        turntable_dof_adr=int(model.jnt_dofadr[hinge]),
        turntable_actuator=_id(model, O.mjOBJ_ACTUATOR, "turntable_motor"),
        platform_geoms=types.MappingProxyType(
            {name: _id(model, O.mjOBJ_GEOM, f"{name}_platform") for t in TEAMS for name in (f"{t}/static", f"{t}/goal")}
        ),
        overview_camera=_id(model, O.mjOBJ_CAMERA, "overview"),
        mid_camera=_id(model, O.mjOBJ_CAMERA, "mid"),
    )
