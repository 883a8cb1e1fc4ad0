"""Typed, validated world configuration: :func:`load_world` reads ``challenge.yaml``.

Every number of the challenge world lives in the YAML; this module gives it types (its sections:
:mod:`pickbus.world.sections`), checks it, and offers the frame helpers the rest of pickbus uses
(world <-> robot base, ``T_ee_camera``, tags).

Frames: ``world`` (turntable centre on the floor, z up); ``base`` (a team's ``panda_link0``);
``tcp`` (hand tool centre point); ``camera`` (OpenCV optical frame: x right, y down, z forward).
Units: m, rad, s, kg, N. Block ids: red static 0-3, blue static 4-7, dynamic 8-15.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeVar

import numpy as np
import numpy.typing as npt
import yaml

from pickbus.errors import ConfigError
from pickbus.geometry import FloatArray
from pickbus.world.sections import (
    BlocksConfig,
    CameraConfig,
    MatchConfig,
    MidCameraConfig,
    OverviewCameraConfig,
    PandaConfig,
    PerturbConfig,
    PlatformConfig,
    REALISM_LEVELS,
    RealismConfig,
    SimConfig,
    TableConfig,
    TagsConfig,
    TeamConfig,
    TurntableConfig,
)

__all__ = [
    "TEAMS",
    "FACES",
    "REALISM_LEVELS",
    "RealismConfig",
    "BlockKind",
    "BlockSpec",
    "TeamRobot",
    "WorldConfig",
    "default_world_path",
    "load_world",
]

#: Team names, in block-id order.
TEAMS: tuple[str, ...] = ("red", "blue")
#: Face index -> outward normal of the face in the block frame.
FACES: tuple[str, ...] = ("+x", "-x", "+y", "-y", "+z", "-z")
#: Number of tags in the tag36h11 family (valid ids are 0..586).
TAG36H11_COUNT = 587

#: Rotation of a camera's OpenCV optical frame (x right, y down, z forward) in its ROS / Gazebo
#: camera link (x forward, y left, z up): optical z = link x, optical x = -link y, optical y = -link z.
_R_LINK_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

BlockKind = Literal["static", "dynamic"]
T = TypeVar("T")


@dataclass(frozen=True)
class BlockSpec:
    """One block's identity: ``block_id`` (0..15), kind, owning team (static only), its tags."""

    block_id: int
    kind: BlockKind
    team: str | None  #: static blocks: owning team; dynamic: None
    index: int  #: index within its group (team's static blocks, or the dynamic blocks)
    tag_ids: tuple[int, ...]  #: six tag ids in FACES order

    @property
    def name(self) -> str:
        """Readable unique name, e.g. ``static_blue_2`` or ``dynamic_5``."""
        return f"static_{self.team}_{self.index}" if self.kind == "static" else f"dynamic_{self.index}"


@dataclass(frozen=True)
class TeamRobot:
    """A team's robot: where its base is, plus the shared Panda facts."""

    team: str
    base_pos_world: FloatArray  #: (3,) panda_link0 origin, world (m)
    base_yaw: float  #: rad about world z
    spec: PandaConfig

    @property
    def T_world_base(self) -> FloatArray:
        """4x4 pose of panda_link0 in the world."""
        c, s = math.cos(self.base_yaw), math.sin(self.base_yaw)
        T = np.eye(4)
        T[:2, :2] = [[c, -s], [s, c]]
        T[:3, 3] = self.base_pos_world
        return T


@dataclass(frozen=True)
class WorldConfig:
    """The whole challenge world (see challenge.yaml for the meaning of every key)."""

    version: int
    frames: Mapping[str, str]
    floor_z: float
    teams: Mapping[str, TeamConfig]
    table: TableConfig
    platform: PlatformConfig
    turntable: TurntableConfig
    blocks: BlocksConfig
    tags: TagsConfig
    camera: CameraConfig
    overview_camera: OverviewCameraConfig
    mid_camera: MidCameraConfig
    panda: PandaConfig
    match: MatchConfig
    perturb: PerturbConfig
    realism: RealismConfig
    sim: SimConfig

    # -- robots and frames

    def robot(self, team: str) -> TeamRobot:
        """The robot of ``team`` ("red" | "blue"): base pose plus the Panda facts."""
        t = self._team(team)
        return TeamRobot(team, np.array(t.base_pos), t.base_yaw, self.panda)

    def _team(self, team: str) -> TeamConfig:
        if team not in self.teams:
            raise ConfigError(f"unknown team {team!r}; valid teams: {', '.join(self.teams)}")
        return self.teams[team]

    def T_world_base(self, team: str) -> FloatArray:
        """4x4 pose of ``team``'s panda_link0 in the world."""
        return self.robot(team).T_world_base

    def world_to_base(self, team: str, p: npt.ArrayLike) -> FloatArray:
        """Points (..., 3) from world to ``team``'s base frame (m)."""
        T = self.T_world_base(team)
        return (np.asarray(p, dtype=float) - T[:3, 3]) @ T[:3, :3]

    def base_to_world(self, team: str, p: npt.ArrayLike) -> FloatArray:
        """Points (..., 3) from ``team``'s base frame to world (m)."""
        T = self.T_world_base(team)
        return np.asarray(p, dtype=float) @ T[:3, :3].T + T[:3, 3]

    @property
    def T_ee_camera(self) -> FloatArray:
        """4x4 nominal camera optical frame (OpenCV) in the hand TCP frame."""
        return np.array(self.camera.T_ee_camera, dtype=float)

    # -- blocks and tags

    @functools.cached_property
    def block_specs(self) -> tuple[BlockSpec, ...]:
        """All blocks in block-id order: red static, blue static, dynamic."""
        out: list[BlockSpec] = []
        for team in TEAMS:
            for i, ids in enumerate(self.tags.static_ids[team]):
                out.append(BlockSpec(len(out), "static", team, i, ids))
        for i, ids in enumerate(self.tags.dynamic_ids):
            out.append(BlockSpec(len(out), "dynamic", None, i, ids))
        return tuple(out)

    def block(self, block_id: int) -> BlockSpec:
        """The block with id ``block_id``."""
        if not 0 <= block_id < len(self.block_specs):
            raise ConfigError(f"unknown block id {block_id}; valid ids: 0..{len(self.block_specs) - 1}")
        return self.block_specs[block_id]

    @functools.cached_property
    def _tag_table(self) -> Mapping[int, tuple[int, int]]:
        return types.MappingProxyType(
            {tag: (b.block_id, face) for b in self.block_specs for face, tag in enumerate(b.tag_ids)}
        )

    def tag_info(self, tag_id: int) -> tuple[int, int]:
        """``(block_id, face)`` carrying ``tag_id``; face indexes :data:`FACES`."""
        info = self._tag_table.get(int(tag_id))
        if info is None:
            raise ConfigError(f"tag id {tag_id} is on no block; valid ids: {_ranges(sorted(self._tag_table))}")
        return info

    def is_block_tag(self, tag_id: int) -> bool:
        """Whether ``tag_id`` is on one of the blocks."""
        return int(tag_id) in self._tag_table

    def face_tags(self, block_id: int) -> tuple[int, ...]:
        """The six tag ids of ``block_id`` in :data:`FACES` order."""
        return self.block(block_id).tag_ids

    def block_rgb(self, block_id: int) -> tuple[float, float, float]:
        """Colour of ``block_id`` (0..1 RGB)."""
        b = self.block(block_id)
        return self.blocks.static_rgb if b.kind == "static" else self.blocks.dynamic_rgb

    def value(self, block_id: int) -> int:
        """Points per mm of altitude of ``block_id``."""
        return self.match.static_value if self.block(block_id).kind == "static" else self.match.dynamic_value

    # -- camera

    @property
    def camera_fx(self) -> float:
        """Focal length of the eye-in-hand camera in px (fx = fy, square pixels)."""
        return self.camera.width / 2 / math.tan(math.radians(self.camera.hfov_deg) / 2)

    @property
    def camera_fovy_deg(self) -> float:
        """Vertical field of view of the eye-in-hand camera (deg)."""
        return math.degrees(2 * math.atan(self.camera.height / 2 / self.camera_fx))

    @property
    def mid_camera_fx(self) -> float:
        """Focal length of the middle camera in px (fx = fy, square pixels)."""
        m = self.mid_camera
        return m.width / 2 / math.tan(math.radians(m.hfov_deg) / 2)

    @property
    def mid_camera_fovy_deg(self) -> float:
        """Vertical field of view of the middle camera (deg)."""
        return math.degrees(2 * math.atan(self.mid_camera.height / 2 / self.mid_camera_fx))

    @property
    def mid_camera_intrinsics(self) -> tuple[float, float, float, float, int, int]:
        """(fx, fy, cx, cy, width, height) of the middle camera: px, OpenCV convention (pixel centres
        at integer coordinates, so the principal point is the image centre ((w - 1) / 2, (h - 1) / 2))."""
        m, f = self.mid_camera, self.mid_camera_fx
        return (f, f, (m.width - 1) / 2, (m.height - 1) / 2, m.width, m.height)

    @property
    def T_world_mid_camera(self) -> FloatArray:
        """4x4 pose of the middle camera's optical frame (OpenCV: x right, y down, z forward) in the world."""
        roll, pitch, yaw = self.mid_camera.rpy
        cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                                  math.cos(yaw), math.sin(yaw))
        R_world_link = (np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
                        @ np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
                        @ np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]]))
        T = np.eye(4)
        T[:3, :3] = R_world_link @ _R_LINK_OPTICAL
        T[:3, 3] = self.mid_camera.pos
        return T

    def to_dict(self) -> dict[str, Any]:
        """Plain-data view (as loaded), e.g. for printing or hashing."""
        return typing.cast(dict[str, Any], _plain(self))


# ----------------------------------------------------------------------------- loading


def default_world_path() -> Path:
    """The packaged ``challenge.yaml``."""
    return Path(__file__).with_name("challenge.yaml")


def load_world(path: Path | None = None, overrides: Mapping[str, Any] | None = None) -> WorldConfig:
    """Load and validate a world config (default: the packaged challenge.yaml).

    ``overrides`` is a nested mapping merged over the file, e.g. ``{"turntable": {"speed": 0.1}}``.
    Unknown keys, missing keys, wrong types and inconsistent values raise ConfigError.
    """
    p = Path(path) if path is not None else default_world_path()
    try:
        raw = yaml.safe_load(p.read_text())
    except FileNotFoundError as e:
        raise ConfigError(f"world config {p} not found") from e
    except yaml.YAMLError as e:
        raise ConfigError(f"world config {p}: invalid YAML: {' '.join(str(e).split())}") from e
    if not isinstance(raw, Mapping):
        raise ConfigError(f"world config {p}: top level must be a mapping")
    if overrides:
        raw = _deep_merge(raw, overrides)
    world = _convert(WorldConfig, raw, "world")
    _validate(world)
    return typing.cast(WorldConfig, world)


def _validate(w: WorldConfig) -> None:
    if set(w.teams) != set(TEAMS):
        raise ConfigError(f"world.teams: need exactly the teams {', '.join(TEAMS)}; got {', '.join(w.teams)}")
    if tuple(w.tags.faces) != FACES:
        raise ConfigError(f"world.tags.faces must be {list(FACES)}")
    if w.tags.family != "tag36h11":
        raise ConfigError(f"world.tags.family: {w.tags.family!r} unsupported; valid: tag36h11")
    if not 0 < w.tags.edge < w.blocks.edge:
        raise ConfigError("world.tags.edge must be positive and smaller than blocks.edge")
    if set(w.tags.static_ids) != set(TEAMS):
        raise ConfigError(f"world.tags.static_ids: need the teams {', '.join(TEAMS)}")
    for team, lists in w.tags.static_ids.items():
        if len(lists) != w.blocks.static.per_team:
            raise ConfigError(f"world.tags.static_ids.{team}: need {w.blocks.static.per_team} blocks")
    if len(w.tags.dynamic_ids) != w.blocks.dynamic.count:
        raise ConfigError(f"world.tags.dynamic_ids: need {w.blocks.dynamic.count} blocks")
    all_ids = [t for b in w.block_specs for t in b.tag_ids]
    if any(len(b.tag_ids) != len(FACES) for b in w.block_specs):
        raise ConfigError("world.tags: every block needs exactly 6 tag ids")
    if len(set(all_ids)) != len(all_ids) or not all(0 <= t < TAG36H11_COUNT for t in all_ids):
        raise ConfigError(f"world.tags: tag ids must be unique and in 0..{TAG36H11_COUNT - 1}")
    r = w.panda
    for key in ("joint_lower", "joint_upper", "velocity_limit", "acceleration_limit", "jerk_limit",
                "torque_limit", "neutral"):
        if len(getattr(r, key)) != 7:
            raise ConfigError(f"world.panda.{key}: need 7 values")
    if len(r.dh_modified) != 8:
        raise ConfigError("world.panda.dh_modified: need 8 rows (7 joints + flange)")
    if not np.all(r.lower < r.upper) or not np.all((r.q_neutral >= r.lower) & (r.q_neutral <= r.upper)):
        raise ConfigError("world.panda: need joint_lower < joint_upper and neutral inside the limits")
    T = w.T_ee_camera
    if T.shape != (4, 4) or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6):
        raise ConfigError("world.camera.T_ee_camera: need a 4x4 rigid transform")
    if w.sim.cone not in ("pyramidal", "elliptic"):
        raise ConfigError(f"world.sim.cone: {w.sim.cone!r}; valid: pyramidal, elliptic")
    if w.sim.contact_condim not in (3, 4, 6):
        raise ConfigError(f"world.sim.contact_condim: {w.sim.contact_condim}; valid: 3, 4, 6")
    positive = {"sim.timestep": w.sim.timestep, "blocks.edge": w.blocks.edge, "blocks.mass": w.blocks.mass,
                "turntable.radius": w.turntable.radius, "camera.width": w.camera.width,
                "camera.height": w.camera.height, "tags.texture_px": w.tags.texture_px}
    for key, v in positive.items():
        if not v > 0:
            raise ConfigError(f"world.{key}: must be positive, got {v}")
    rc = w.realism.camera
    if not (0 < rc.latency_s[0] <= rc.latency_s[1] and 0 <= rc.drop_probability < 1 and 1 <= rc.jpeg_quality <= 100
            and rc.exposure_s >= 0 and rc.blur_depth_m > 0 and w.realism.harsh_factor >= 1):
        raise ConfigError("world.realism: need 0 < latency lo <= hi, 0 <= drop_probability < 1, jpeg_quality in "
                          "1..100, exposure_s >= 0, blur_depth_m > 0, harsh_factor >= 1")
    if not 0 < w.camera.hfov_deg < 180:
        raise ConfigError("world.camera.hfov_deg: must be in (0, 180)")
    mc = w.mid_camera
    if not (mc.width > 0 and mc.height > 0 and 0 < mc.hfov_deg < 180 and mc.rate_hz > 0
            and 0 <= mc.depth_range[0] < mc.depth_range[1]):
        raise ConfigError("world.mid_camera: need width, height > 0, hfov_deg in (0, 180), rate_hz > 0 and "
                          "0 <= depth_range lo < hi")
    if not all(math.isfinite(v) for v in (*mc.pos, *mc.rpy)):
        raise ConfigError("world.mid_camera: pos and rpy must be finite")


def _deep_merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = dict(base)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


def _ranges(ids: list[int]) -> str:
    """Sorted ``[0, 1, 2, 5]`` -> ``"0-2, 5"``."""
    runs: list[list[int]] = []
    for i in ids:
        if runs and i == runs[-1][1] + 1:
            runs[-1][1] = i
        else:
            runs.append([i, i])
    return ", ".join(f"{a}-{b}" if b != a else f"{a}" for a, b in runs)


# Strict YAML -> dataclass conversion driven by the type hints above. Supported field types:
# float, int, bool, str, tuple[T, ...], tuple[T1, T2, ...], Mapping[str, T], nested dataclasses.


def _convert(tp: Any, value: Any, path: str) -> Any:
    origin = typing.get_origin(tp)
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        return _dataclass(tp, value, path)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path}: expected a number, got {value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path}: expected an integer, got {value!r}")
        return int(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: expected a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{path}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, f"{path}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{path}: expected a list of {len(args)} values, got {len(value)}")
        return tuple(_convert(a, v, f"{path}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
    if origin is Mapping:
        key_t, val_t = typing.get_args(tp)
        if not isinstance(value, Mapping):
            raise ConfigError(f"{path}: expected a mapping, got {value!r}")
        return types.MappingProxyType(
            {_convert(key_t, k, f"{path} key"): _convert(val_t, v, f"{path}.{k}") for k, v in value.items()}
        )
    raise TypeError(f"{path}: unsupported field type {tp!r}")  # a schema bug, not a config error


def _dataclass(cls: type, value: Any, path: str) -> Any:
    if not isinstance(value, Mapping):
        raise ConfigError(f"{path}: expected a mapping, got {value!r}")
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(str(k) for k in value if k not in names)
    if unknown:
        raise ConfigError(f"{path}: unknown key(s) {', '.join(unknown)}; valid keys: {', '.join(names)}")
    missing = [n for n in names if n not in value]
    if missing:
        raise ConfigError(f"{path}: missing key(s) {', '.join(missing)}; valid keys: {', '.join(names)}")
    return cls(**{n: _convert(hints[n], value[n], f"{path}.{n}") for n in names})


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {k: _plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple):
        return [_plain(v) for v in obj]
    return obj
