"""The sections of the world configuration (``challenge.yaml``): one frozen dataclass each.

:class:`~pickbus.world.config.WorldConfig` holds one of each; :func:`pickbus.world.config.load_world`
fills them from the YAML (unknown keys rejected, types checked). Units: m, rad, s, kg, N; frames as
in :mod:`pickbus.world.config`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from pickbus.geometry import FloatArray

__all__ = ["TeamConfig", "TableConfig", "PlatformConfig", "TurntableConfig", "StaticBlocksConfig", "DynamicBlocksConfig", "OrientationConfig", "BlocksConfig", "TagsConfig", "CameraConfig", "OverviewCameraConfig", "MidCameraConfig", "GripperConfig", "PandaConfig", "MatchConfig", "PerturbConfig", "CameraRealismConfig", "RobotRealismConfig", "WorldRealismConfig", "RealismConfig", "SimConfig", "REALISM_LEVELS"]


@dataclass(frozen=True)
class TeamConfig:
    """One team's fixed geometry (world frame, m / rad)."""

    base_pos: tuple[float, float, float]  #: panda_link0 origin, world
    base_yaw: float  #: rotation of the base about world z
    static_platform_xy: tuple[float, float]  #: centre of the static-block platform top, world
    goal_platform_xy: tuple[float, float]  #: centre of the goal platform top, world


@dataclass(frozen=True)
class TableConfig:
    """A team table, centred under its robot base."""

    size: tuple[float, float, float]  #: x, y, thickness (m)
    top_z: float  #: surface height, world (m)


@dataclass(frozen=True)
class PlatformConfig:
    """Static-block and goal platforms: square tops on pedestals standing on the table."""

    size: tuple[float, float]  #: x, y of the top (m)
    top_z: float  #: nominal top surface height, world (m)


@dataclass(frozen=True)
class TurntableConfig:
    """The shared turntable's upper disk."""

    centre_xy: tuple[float, float]  #: nominal centre, world (m)
    radius: float  #: m
    thickness: float  #: m
    top_z: float  #: nominal top surface height, world (m)
    speed: float  #: nominal angular speed, rad/s, counter-clockwise seen from +z is positive


@dataclass(frozen=True)
class StaticBlocksConfig:
    """Static blocks: a 2 x 2 grid on each team's static platform."""

    per_team: int
    grid_offset: float  #: grid points at platform centre +- this in x and y (m)
    noise: float  #: uniform +- noise in x and y (m)


@dataclass(frozen=True)
class DynamicBlocksConfig:
    """Dynamic blocks on the turntable: ``angle_i = (2 pi / count) (i + u)``, u in +-angle_jitter."""

    count: int
    radius: float  #: nominal radius from the turntable centre (m)
    radius_noise: float  #: uniform +- (m)
    angle_jitter: float  #: bound of u (in units of the slot, see above)


@dataclass(frozen=True)
class OrientationConfig:
    """Block orientation: ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""

    roll_pitch_choices: tuple[float, ...]  #: roll and pitch are each drawn from these (rad)
    yaw_range: tuple[float, float]  #: yaw uniform in [lo, hi) (rad)


@dataclass(frozen=True)
class BlocksConfig:
    """The cubes."""

    edge: float  #: cube edge (m)
    mass: float  #: kg
    friction: float  #: sliding friction coefficient
    static_rgb: tuple[float, float, float]  #: 0..1
    dynamic_rgb: tuple[float, float, float]  #: 0..1
    static: StaticBlocksConfig
    dynamic: DynamicBlocksConfig
    orientation: OrientationConfig


@dataclass(frozen=True)
class TagsConfig:
    """AprilTags on the cube faces; ids per block in ``faces`` order."""

    family: str
    edge: float  #: edge of the tag's black square (m)
    texture_px: int  #: texture pixels per cube face edge
    faces: tuple[str, ...]
    static_ids: Mapping[str, tuple[tuple[int, ...], ...]]
    dynamic_ids: tuple[tuple[int, ...], ...]


@dataclass(frozen=True)
class CameraConfig:
    """Eye-in-hand camera (nominal)."""

    width: int  #: px
    height: int  #: px
    hfov_deg: float  #: horizontal field of view (deg)
    rate_hz: float
    T_ee_camera: tuple[tuple[float, ...], ...]  #: 4x4, camera optical frame in the TCP frame


@dataclass(frozen=True)
class OverviewCameraConfig:
    """A fixed camera looking at the arena (rendering only)."""

    pos: tuple[float, float, float]  #: world (m)
    lookat: tuple[float, float, float]  #: world point at the image centre (m)
    fovy_deg: float  #: vertical field of view (deg)
    width: int  #: default render size (px)
    height: int


@dataclass(frozen=True)
class MidCameraConfig:
    """The fixed middle depth camera between the teams (the course world's ``kinect``: RGB and depth).

    ``pos`` and ``rpy`` are the pose of the sensor link as the course's SDF gives it (x forward, z up
    in the image; R = Rz(yaw) Ry(pitch) Rx(roll)); the published frame is its OpenCV optical frame
    (:attr:`WorldConfig.T_world_mid_camera`).
    """

    pos: tuple[float, float, float]  #: world (m)
    rpy: tuple[float, float, float]  #: roll, pitch, yaw of the sensor link in the world (rad)
    width: int  #: px
    height: int  #: px
    hfov_deg: float  #: horizontal field of view (deg); fx = fy (square pixels)
    rate_hz: float  #: frames per second of sim time
    depth_range: tuple[float, float]  #: m along the optical axis; depth outside it is NaN


@dataclass(frozen=True)
class GripperConfig:
    """Franka Hand."""

    width_min: float  #: total opening (m)
    width_max: float  #: m
    max_force: float  #: continuous grasp force (N)
    held_width: tuple[float, float]  #: a block is held when the width is inside [lo, hi] (m)


@dataclass(frozen=True)
class PandaConfig:
    """Franka Emika Panda facts (7 joints; rad, rad/s, rad/s^2, rad/s^3, N m)."""

    joint_lower: tuple[float, ...]
    joint_upper: tuple[float, ...]
    velocity_limit: tuple[float, ...]
    acceleration_limit: tuple[float, ...]
    jerk_limit: tuple[float, ...]
    torque_limit: tuple[float, ...]
    dh_modified: tuple[tuple[float, float, float], ...]  #: [alpha_{i-1}, a_{i-1}, d_i], 7 joints + flange
    tcp_offset: float  #: TCP distance past the flange along its z (m)
    tcp_yaw: float  #: TCP rotation about the flange z (rad)
    neutral: tuple[float, ...]  #: neutral joint configuration (rad)
    gripper: GripperConfig

    @property
    def lower(self) -> FloatArray:
        """(7,) lower joint limits, rad."""
        return np.array(self.joint_lower)

    @property
    def upper(self) -> FloatArray:
        """(7,) upper joint limits, rad."""
        return np.array(self.joint_upper)

    @property
    def q_neutral(self) -> FloatArray:
        """(7,) neutral pose, rad."""
        return np.array(self.neutral)

    @property
    def T_flange_tcp(self) -> FloatArray:
        """4x4 TCP frame in the flange frame."""
        c, s = math.cos(self.tcp_yaw), math.sin(self.tcp_yaw)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, self.tcp_offset], [0, 0, 0, 1.0]])


@dataclass(frozen=True)
class MatchConfig:
    """Match rules: points = value x altitude (mm of the block centre above the goal top)."""

    duration: float  #: s
    static_value: int
    dynamic_value: int


@dataclass(frozen=True)
class PerturbConfig:
    """Half-ranges of the uniform perturbations applied when a layout asks for them."""

    camera_pos: float  #: m per axis of the camera extrinsics
    camera_rot_deg: float  #: deg per axis about the camera frame axes
    platform_height: float  #: m, each platform top and the turntable top
    goal_xy: float  #: m per axis of each goal platform
    turntable_speed_frac: float  #: actual speed = nominal x (1 + u), u in +- this
    turntable_centre: float  #: m per axis


#: Realism levels of the sim (``--realism``): no effect, the typical magnitudes, twice them + a side light.
REALISM_LEVELS: tuple[str, ...] = ("off", "typical", "harsh")


@dataclass(frozen=True)
class CameraRealismConfig:
    """Eye-in-hand camera effects at the ``typical`` level (8-bit digital numbers DN, s, px)."""

    read_noise_dn: float  #: read noise std (DN)
    shot_gain_dn: float  #: shot noise: variance = shot_gain_dn x signal (DN^2, signal in DN)
    exposure_s: float  #: exposure time: motion blur from the camera's own motion during it (s)
    blur_depth_m: float  #: scene depth at which the camera's translation is turned into image motion (m)
    light_amplitude: float  #: exposure / light level x (1 + a sin(...)) over the match (fraction)
    light_period_s: tuple[float, float]  #: periods of the two slow light-level waves (s)
    distortion: tuple[float, float, float, float, float]  #: OpenCV plumb_bob k1 k2 p1 p2 k3 (published)
    jpeg_quality: int  #: JPEG quality of every frame (harsh: 100 - 2 x (100 - this))
    latency_s: tuple[float, float]  #: exposure -> arrival, uniform in [lo, hi] (s; harsh: x2)
    drop_probability: float  #: chance that a frame never arrives


@dataclass(frozen=True)
class RobotRealismConfig:
    """Robot measurement effects at the ``typical`` level (rad, rad/s, N m, m): std of white noise
    on every sample, and a per-joint constant bias of the external torque (uniform +- this)."""

    q_noise_rad: float
    dq_noise_rad_s: float
    tau_ext_noise_nm: float
    tau_ext_bias_nm: float
    gripper_width_noise_m: float


@dataclass(frozen=True)
class WorldRealismConfig:
    """Physical variation of the world (``typical`` and ``harsh`` alike)."""

    block_friction_frac: float  #: each block's sliding friction x (1 + u), u uniform in +- this
    block_mass_frac: float  #: each block's mass (and inertia) x (1 + u), u uniform in +- this
    turntable_drift_frac: float  #: turntable speed x (1 + d(t)), |d| <= this (two slow waves)
    turntable_drift_period_s: tuple[float, float]  #: periods of the two waves (s)


@dataclass(frozen=True)
class RealismConfig:
    """Sim-to-real effects, applied by the sim only (hidden from the services, like the perturbation)."""

    harsh_factor: float  #: ``harsh`` multiplies the camera and robot effects by this
    harsh_light_dir: tuple[float, float, float]  #: ``harsh``: the sun comes from this direction (world)
    harsh_light_diffuse: float  #: ... with this diffuse level (0..1)
    camera: CameraRealismConfig
    robot: RobotRealismConfig
    world: WorldRealismConfig


@dataclass(frozen=True)
class SimConfig:
    """MuJoCo simulation choices (not challenge facts)."""

    timestep: float  #: s
    turntable_mass: float  #: kg
    turntable_kv: float  #: N m s / rad of the turntable velocity actuator
    gripper_kp: float  #: N / m on the finger tendon (per-finger opening)
    gripper_kv: float  #: N s / m
    gripper_speed: float  #: m/s default opening rate of the finger reference
    contact_condim: int  #: condim of cubes and finger pads (3, 4 or 6)
    torsional_friction: float  #: m
    rolling_friction: float  #: m
    contact_solref: tuple[float, float]  #: (timeconst s, damping ratio) of cube and finger contacts
    contact_solimp: tuple[float, float, float]  #: (d0, dwidth, width m) of cube and finger contacts
    impratio: float
    cone: str  #: "pyramidal" | "elliptic"
    eye_low_poly_arms: bool  #: eye-in-hand renders draw the arms' collision meshes instead of the visual ones
    overview_low_poly_arms: bool  #: the overview camera's renders (the video) do so too
    render_samples: int  #: offscreen multisampling samples (0 = off)
    block_clearance: float  #: m above the support at spawn
    sleep: bool  #: MuJoCo island sleeping: bodies at rest are not simulated until something touches them


# ----------------------------------------------------------------------------- derived views
