"""Derived Foxglove channels: our messages converted to ``foxglove.*`` schemas so Foxglove shows a
recording or the live bus without any set-up.

One derivation for both: the recorder adds these channels to the file next to the originals
(channel metadata ``derived=true``; the player never replays them) and ``pickbus view`` serves them
over Foxglove's WebSocket protocol. Topics are ``foxglove/<kind>/<rel>`` where ``<rel>`` is the
source key without ``pickbus/<cell>/`` (the layout ``foxglove/pickbus-layout.json`` names them):

============================================  =============================  =====================
source (type, key)                            derived topic                  foxglove schema
============================================  =============================  =====================
CameraImage ``robot/<arm>/camera/image``      ``foxglove/image/<rel>``       CompressedImage (jpeg
                                                                             or png) or RawImage
                                              ``foxglove/calibration/<rel>`` CameraCalibration
                                              ``foxglove/tf/<rel>``          FrameTransforms
                                                                             (TCP -> camera)
JointState ``robot/<arm>/joint_state``        ``foxglove/tf/<rel>``          FrameTransforms
                                                                             (world -> base ->
                                                                             link1..8, TCP)
BlockDetections ``perception/<arm>/...``      ``foxglove/tf/<rel>``,         FrameTransforms,
                                              ``foxglove/scene/<rel>``       SceneUpdate (cubes)
SimTruth ``sim/truth``                        ``foxglove/tf/<rel>``,         FrameTransforms,
                                              ``foxglove/scene/<rel>``       SceneUpdate (cubes)
MatchScore, MatchEvent, CommandResult,       ``foxglove/log``               Log
ServiceStatus (state, phase or error changes)
============================================  =============================  =====================

Frame names (the sim bridge's): ``world``; ``<arm>/panda_link0`` (robot base, or the JointState's
``frame_id``); ``<arm>/panda_link1`` .. ``<arm>/panda_link7``, ``<arm>/flange``, ``<arm>/tcp``
(hand TCP, the parent of the camera's extrinsics); the camera's ``header.frame_id`` (parent: the
extrinsics' ``parent_frame_id`` or ``<arm>/tcp``); ``truth/<block_id>`` (parent ``world``);
``<arm>/detected/<block_id>`` (parent: the detections' ``frame_id``).

Link frames come from forward kinematics. The FK provider is a hook: :func:`default_fk` uses
``pickbus.kin.fk.fk_frames`` (the kinematics library's numpy FK) when it can be
imported; pass ``fk=`` to :class:`FoxgloveDeriver` to use another one, or ``fk=None`` (or when the
module is missing) to publish only the world -> base transforms.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.KeyValuePair_pb2 import KeyValuePair
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Pose_pb2 import Pose as FgPose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion as FgQuaternion
from foxglove_schemas_protobuf.RawImage_pb2 import RawImage
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3 as FgVector3
from google.protobuf.duration_pb2 import Duration
from google.protobuf.message import Message
from google.protobuf.timestamp_pb2 import Timestamp

from pickbus.bus import keys
from pickbus.bus.keys import ARMS
from pickbus.geometry import FloatArray, quat_from_matrix
from pickbus.v1 import camera_pb2, common_pb2, match_pb2, perception_pb2, robot_pb2, sim_pb2

__all__ = [
    "FoxgloveDeriver",
    "FkFn",
    "default_fk",
    "load_world",
    "stamp",
    "image_message",
    "camera_calibration",
    "camera_transform",
    "arm_transforms",
    "detections_transforms",
    "detections_scene",
    "truth_transforms",
    "truth_scene",
    "score_log",
    "event_log",
    "command_result_log",
    "status_log",
    "LINK_FRAMES",
]

_log = logging.getLogger("pickbus.viz.foxglove")

#: Frame name suffixes of the FK frames (in the order of ``fk_frames``: link1..7, flange, tcp).
LINK_FRAMES: tuple[str, ...] = tuple(f"panda_link{i}" for i in range(1, 8)) + ("flange", "tcp")
DEFAULT_EDGE_M = 0.0508

#: FK provider: q (7,) rad -> (9, 4, 4) homogeneous transforms T_base_<LINK_FRAMES[i]>.
FkFn = Callable[[FloatArray], FloatArray]

_STATIC_RGBA = (0.62, 0.62, 0.62, 1.0)
_DYNAMIC_RGBA = (0.95, 0.82, 0.15, 1.0)
_TEAM_RGBA = {"red": (0.85, 0.2, 0.2, 0.6), "blue": (0.2, 0.35, 0.9, 0.6)}


def default_fk() -> FkFn | None:
    """The kinematics library's FK (``pickbus.kin.fk.fk_frames``), or None when that
    module is not importable (then only base frames are derived)."""
    try:
        from pickbus.kin import fk as fk_mod
    except Exception as exc:  # the hook: FK is optional here
        _log.info("FK unavailable; deriving base frames only", extra={"fields": {"error": repr(exc)}})
        return None
    fn = getattr(fk_mod, "fk_frames", None)
    if fn is None:
        return None

    def fk(q: FloatArray) -> FloatArray:
        return np.asarray(fn(q), dtype=np.float64)

    return fk


def load_world(path: str | Path | None) -> dict[str, Any] | None:
    """Parse a world YAML file (None -> None)."""
    if path is None:
        return None
    import yaml

    with open(path, encoding="utf-8") as f:
        data = yaml.safe_load(f)
    return data if isinstance(data, dict) else None


def default_world_path() -> Path | None:
    """The packaged challenge world (``pickbus/world/challenge.yaml``) if present."""
    import pickbus

    p = Path(pickbus.__file__).resolve().parent / "world" / "challenge.yaml"
    return p if p.is_file() else None


# ---------------------------------------------------------------------------------------------
# small helpers
# ---------------------------------------------------------------------------------------------
def _enum_name(enum: Any, value: int) -> str:
    """An enum value's name; a value this build does not know (proto3 enums are open) as ``UNKNOWN_<n>``."""
    try:
        return str(enum.Name(value))
    except ValueError:
        return f"UNKNOWN_{value}"


def stamp(ns: int) -> Timestamp:
    """A protobuf Timestamp from nanoseconds (bus time)."""
    ns = max(0, int(ns))
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


def _color(rgba: Sequence[float]) -> Color:
    return Color(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])


def _ft(t_ns: int, parent: str, child: str, xyz: Sequence[float], q: Sequence[float]) -> FrameTransform:
    return FrameTransform(timestamp=stamp(t_ns), parent_frame_id=parent, child_frame_id=child,
                          translation=FgVector3(x=xyz[0], y=xyz[1], z=xyz[2]),
                          rotation=FgQuaternion(x=q[0], y=q[1], z=q[2], w=q[3]))


def _ft_pose(t_ns: int, parent: str, child: str, pose: common_pb2.Pose) -> FrameTransform:
    p, o = pose.position, pose.orientation
    q = (o.x, o.y, o.z, o.w) if (o.x or o.y or o.z or o.w) else (0.0, 0.0, 0.0, 1.0)
    return _ft(t_ns, parent, child, (p.x, p.y, p.z), q)


def _fg_pose(pose: common_pb2.Pose) -> FgPose:
    p, o = pose.position, pose.orientation
    w = o.w if (o.x or o.y or o.z or o.w) else 1.0
    return FgPose(position=FgVector3(x=p.x, y=p.y, z=p.z), orientation=FgQuaternion(x=o.x, y=o.y, z=o.z, w=w))


def _arm_of(key: str, frame_id: str = "") -> str:
    p = keys.split_key(key)
    if p is not None and p.arm:
        return p.arm
    head = frame_id.split("/", 1)[0]
    if head in ARMS:
        return head
    return p.topic.split("/", 1)[0] if p is not None and p.topic else "robot"


def _stamp_of(header: common_pb2.Header, fallback_ns: int) -> int:
    return header.stamp_ns if header.stamp_ns > 0 else fallback_ns


# ---------------------------------------------------------------------------------------------
# converters (pure functions)
# ---------------------------------------------------------------------------------------------
def image_message(img: camera_pb2.CameraImage, fmt: str = "jpeg", jpeg_quality: int = 80,
                  t_ns: int = 0) -> CompressedImage | RawImage | None:
    """A CameraImage as foxglove.CompressedImage (``fmt`` jpeg|png) or foxglove.RawImage (``raw``).

    Already-compressed JPEG/PNG images pass through as CompressedImage. None if the image is empty
    or malformed.
    """
    ts = stamp(_stamp_of(img.header, t_ns))
    frame = img.header.frame_id
    if img.encoding in (camera_pb2.CameraImage.JPEG, camera_pb2.CameraImage.PNG):
        f = "jpeg" if img.encoding == camera_pb2.CameraImage.JPEG else "png"
        return CompressedImage(timestamp=ts, frame_id=frame, data=img.data, format=f)
    if img.encoding != camera_pb2.CameraImage.RGB8 or not img.width or not img.height:
        return None
    step = img.step or img.width * 3
    if len(img.data) < step * img.height:
        return None
    if fmt == "raw":
        return RawImage(timestamp=ts, frame_id=frame, width=img.width, height=img.height, encoding="rgb8",
                        step=step, data=img.data)
    import cv2

    arr = np.frombuffer(img.data, dtype=np.uint8, count=step * img.height).reshape(img.height, step)
    rgb = arr[:, : img.width * 3].reshape(img.height, img.width, 3)
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)
    if fmt == "png":
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
        fmt = "jpeg"
    if not ok:
        return None
    return CompressedImage(timestamp=ts, frame_id=frame, data=buf.tobytes(), format=fmt)


def camera_calibration(img: camera_pb2.CameraImage, t_ns: int = 0) -> CameraCalibration | None:
    """foxglove.CameraCalibration from the image's pinhole intrinsics (None if it has none)."""
    k = img.intrinsics
    if not (k.fx and k.fy):
        return None
    D = list(k.distortion)
    return CameraCalibration(
        timestamp=stamp(_stamp_of(img.header, t_ns)), frame_id=img.header.frame_id,
        width=k.width or img.width, height=k.height or img.height,
        distortion_model="plumb_bob" if D else "", D=D,
        K=[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
        R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        P=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0])


def camera_transform(img: camera_pb2.CameraImage, arm: str, t_ns: int = 0) -> FrameTransforms | None:
    """The camera's extrinsics (TCP -> camera optical frame) as FrameTransforms, if present."""
    e = img.extrinsics
    if not e.HasField("pose"):
        return None
    child = e.child_frame_id or img.header.frame_id
    if not child:
        return None
    parent = e.parent_frame_id or f"{arm}/tcp"
    return FrameTransforms(transforms=[_ft_pose(_stamp_of(img.header, t_ns), parent, child, e.pose)])


def base_transform(world: dict[str, Any] | None, arm: str, base_frame: str, t_ns: int) -> FrameTransform | None:
    """world -> robot base from the world config's ``teams.<arm>.base_pos`` / ``base_yaw``."""
    try:
        team = (world or {})["teams"][arm]
        x, y, z = (float(v) for v in team["base_pos"])
        yaw = float(team.get("base_yaw", 0.0))
    except (KeyError, TypeError, ValueError):
        return None
    return _ft(t_ns, "world", base_frame, (x, y, z), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)))


def arm_transforms(js: robot_pb2.JointState, arm: str, world: dict[str, Any] | None = None,
                   fk: FkFn | None = None, t_ns: int = 0) -> FrameTransforms:
    """world -> base (from the world config) and base -> link1..8 and TCP (from ``fk``)."""
    t = _stamp_of(js.header, t_ns)
    base = js.header.frame_id or f"{arm}/panda_link0"
    out = FrameTransforms()
    bt = base_transform(world, arm, base, t)
    if bt is not None:
        out.transforms.append(bt)
    if fk is not None and len(js.position) >= 7:
        try:
            frames = fk(np.asarray(js.position[:7], dtype=np.float64))
        except Exception as exc:
            _log.debug("fk failed: %r", exc)
            return out
        for name, T in zip(LINK_FRAMES, frames):
            out.transforms.append(_ft(t, base, f"{arm}/{name}", T[:3, 3], quat_from_matrix(T[:3, :3])))
    return out


def detections_transforms(d: perception_pb2.BlockDetections, arm: str, t_ns: int = 0) -> FrameTransforms:
    """base -> ``<arm>/detected/<block_id>`` for every detection."""
    t = _stamp_of(d.header, t_ns)
    parent = d.header.frame_id or f"{arm}/panda_link0"
    return FrameTransforms(transforms=[
        _ft_pose(t, parent, f"{arm}/detected/{b.block_id or i}", b.pose) for i, b in enumerate(d.detections)])


def _cube(pose: common_pb2.Pose, edge: float, rgba: Sequence[float]) -> CubePrimitive:
    return CubePrimitive(pose=_fg_pose(pose), size=FgVector3(x=edge, y=edge, z=edge), color=_color(rgba))


def detections_scene(d: perception_pb2.BlockDetections, arm: str, edge: float = DEFAULT_EDGE_M,
                     t_ns: int = 0, lifetime_s: float = 0.5) -> SceneUpdate:
    """One cube entity per detected block, in the detections' frame, expiring after ``lifetime_s``."""
    t = _stamp_of(d.header, t_ns)
    frame = d.header.frame_id or f"{arm}/panda_link0"
    life = Duration(seconds=int(lifetime_s), nanos=int((lifetime_s % 1) * 1e9))
    rgba = _TEAM_RGBA.get(arm, (0.3, 0.9, 0.3, 0.6))
    ents = []
    for i, b in enumerate(d.detections):
        ents.append(SceneEntity(
            timestamp=stamp(t), frame_id=frame, id=f"{arm}/detected/{b.block_id or i}", lifetime=life,
            cubes=[_cube(b.pose, edge, rgba)],
            metadata=[KeyValuePair(key="confidence", value=f"{b.confidence:.2f}"),
                      KeyValuePair(key="kind", value=_enum_name(perception_pb2.BlockKind, b.kind)),
                      KeyValuePair(key="up_face", value=b.up_face)]))
    return SceneUpdate(entities=ents)


def truth_transforms(truth: sim_pb2.SimTruth, t_ns: int = 0) -> FrameTransforms:
    """world -> ``truth/<block_id>`` for every block."""
    t = _stamp_of(truth.header, t_ns)
    parent = truth.header.frame_id or "world"
    return FrameTransforms(transforms=[_ft_pose(t, parent, f"truth/{b.block_id}", b.pose) for b in truth.blocks])


def truth_scene(truth: sim_pb2.SimTruth, edge: float = DEFAULT_EDGE_M, t_ns: int = 0) -> SceneUpdate:
    """One cube per true block (grey static, yellow dynamic), replaced by id on every update."""
    t = _stamp_of(truth.header, t_ns)
    frame = truth.header.frame_id or "world"
    ents = []
    for b in truth.blocks:
        rgba = _DYNAMIC_RGBA if b.kind == perception_pb2.DYNAMIC else _STATIC_RGBA
        ents.append(SceneEntity(timestamp=stamp(t), frame_id=frame, id=f"truth/{b.block_id}",
                                cubes=[_cube(b.pose, edge, rgba)],
                                metadata=[KeyValuePair(key="team", value=b.team),
                                          KeyValuePair(key="kind", value=_enum_name(perception_pb2.BlockKind, b.kind))]))
    return SceneUpdate(entities=ents)


def score_log(score: match_pb2.MatchScore, t_ns: int = 0) -> Log:
    """The score as a foxglove.Log line (``FINAL`` on the final summary)."""
    teams = " ".join(f"{t.team}={t.score:g} (static {t.static_stacked}, dynamic {t.dynamic_stacked}"
                     f"{', TOPPLED' if t.toppled else ''})" for t in score.teams)
    head = "FINAL score" if score.final else "score"
    return Log(timestamp=stamp(_stamp_of(score.header, t_ns)), level=Log.INFO, name="referee",
               message=f"{head} at {score.match_time_s:.1f}/{score.duration_s:.0f} s: {teams}")


def event_log(ev: match_pb2.MatchEvent, t_ns: int = 0) -> Log:
    """A referee event (stacked, removed, toppled, final) as a foxglove.Log line (toppled: warning)."""
    level = Log.WARNING if ev.kind in ("toppled", "removed") else Log.INFO
    what = f"{ev.team} {ev.kind}" + (f" {ev.block_id}" if ev.block_id else "")
    return Log(timestamp=stamp(_stamp_of(ev.header, t_ns)), level=level, name="referee",
               message=what + (f": {ev.message}" if ev.message else ""))


def command_result_log(cr: robot_pb2.CommandResult, arm: str, t_ns: int = 0) -> Log:
    """An accepted (info) or refused (warning) command as a foxglove.Log line."""
    what = cr.command_type.rsplit(".", 1)[-1] or "command"
    if cr.accepted:
        msg, level = f"{arm}: {what} {cr.command_id} accepted", Log.INFO
    else:
        msg = f"{arm}: {what} {cr.command_id} refused ({_enum_name(robot_pb2.RefusalCode, cr.code)}): {cr.message}"
        level = Log.WARNING
    return Log(timestamp=stamp(_stamp_of(cr.header, t_ns)), level=level, name=f"robot/{arm}", message=msg)


def status_log(st: common_pb2.ServiceStatus, prev: common_pb2.ServiceStatus | None, t_ns: int = 0) -> Log | None:
    """A Log line when a service's state, phase or last error changed (None otherwise)."""
    if prev is not None and (prev.state, prev.phase, prev.last_error) == (st.state, st.phase, st.last_error):
        return None
    state = _enum_name(common_pb2.ServiceStatus.State, st.state)
    level = {common_pb2.ServiceStatus.FAULT: Log.ERROR, common_pb2.ServiceStatus.DEGRADED: Log.WARNING}.get(
        st.state, Log.INFO)
    msg = f"{st.service}: {state}" + (f" phase={st.phase}" if st.phase else "")
    if st.last_error:
        msg += f" error={st.last_error}"
    return Log(timestamp=stamp(_stamp_of(st.header, t_ns)), level=level, name=st.service or "service", message=msg)


# ---------------------------------------------------------------------------------------------
# the deriver used by the recorder and the live view
# ---------------------------------------------------------------------------------------------
_IMAGE = camera_pb2.CameraImage.DESCRIPTOR.full_name
_JOINTS = robot_pb2.JointState.DESCRIPTOR.full_name
_DETS = perception_pb2.BlockDetections.DESCRIPTOR.full_name
_TRUTH = sim_pb2.SimTruth.DESCRIPTOR.full_name
_SCORE = match_pb2.MatchScore.DESCRIPTOR.full_name
_EVENT = match_pb2.MatchEvent.DESCRIPTOR.full_name
_STATUS = common_pb2.ServiceStatus.DESCRIPTOR.full_name
_RESULT = robot_pb2.CommandResult.DESCRIPTOR.full_name
WANTED_TYPES = frozenset({_IMAGE, _JOINTS, _DETS, _TRUTH, _SCORE, _EVENT, _STATUS, _RESULT})

_UNSET: Any = object()


class FoxgloveDeriver:
    """Turns bus samples (recorded or live) into derived Foxglove messages (see the module docstring).

    image_format: ``jpeg`` (default), ``png``, ``raw`` or ``off``.
    image_hz / tf_hz: per-key decimation in bus time (0 = every message).
    fk: FK provider (default: :func:`default_fk`; None = base frames only).
    """

    def __init__(self, world: dict[str, Any] | None = None, *, image_format: str = "jpeg",
                 jpeg_quality: int = 80, image_hz: float = 0.0, tf_hz: float = 50.0,
                 fk: FkFn | None = _UNSET) -> None:
        if image_format not in ("jpeg", "png", "raw", "off"):
            raise ValueError(f"image format {image_format!r} is not one of jpeg, png, raw, off")
        self.world = world
        self.image_format = image_format
        self.jpeg_quality = jpeg_quality
        self.image_period_ns = int(1e9 / image_hz) if image_hz > 0 else 0
        self.tf_period_ns = int(1e9 / tf_hz) if tf_hz > 0 else 0
        self.fk = default_fk() if fk is _UNSET else fk
        try:
            self.edge = float((world or {})["blocks"]["edge"])
        except (KeyError, TypeError, ValueError):
            self.edge = DEFAULT_EDGE_M
        self._last: dict[tuple[str, str], int] = {}
        self._calib: dict[str, tuple[bytes, int]] = {}  # key -> (intrinsics bytes, last log time)
        self._status: dict[str, common_pb2.ServiceStatus] = {}

    @staticmethod
    def wants(type_name: str) -> bool:
        """Whether samples of this type produce derived channels."""
        return type_name in WANTED_TYPES

    def plan(self, key: str, type_name: str, t: int) -> tuple[bool, bool]:
        """Decimation (per key, bus time): (derive this sample at all, include the image). Call once
        per sample, then :meth:`derive` with ``with_image`` (cheap; the recorder calls it on its
        writer thread so decimated samples never reach the deriving thread)."""
        if type_name == _JOINTS:
            return self._tick("tf", key, t, self.tf_period_ns), False
        if type_name == _IMAGE:
            img = self.image_format != "off" and self._tick("image", key, t, self.image_period_ns)
            return img or self._calib_due(key, t), img
        return type_name in WANTED_TYPES, False

    def _tick(self, kind: str, key: str, t: int, period: int) -> bool:
        """True once per ``period`` grid cell of bus time (so bursty arrivals still give the rate)."""
        if period <= 0:
            return True
        due = self._last.get((kind, key))
        if due is not None and t < due and due - t <= 2 * period:  # (a clock restart re-arms it)
            return False
        self._last[(kind, key)] = (t // period + 1) * period
        return True

    def _calib_due(self, key: str, t: int) -> bool:
        prev = self._calib.get(key)
        return prev is None or t - prev[1] >= 1_000_000_000

    @staticmethod
    def rel(key: str) -> str:
        """The ``<rel>`` of a derived topic: the key without ``pickbus/<cell>/``."""
        p = keys.split_key(key)
        return p.rel if p is not None else key

    def channels(self, key: str, type_name: str) -> list[tuple[str, str]]:
        """The derived (topic, full type name) pairs samples of ``key`` can give (:meth:`derive`),
        for a consumer that makes its channels ahead. Not the image of ``raw``: a camera's JPEG or
        PNG frames pass through as CompressedImage, others become RawImage, so its type waits for
        the first frame."""
        rel = self.rel(key)
        tf, scene, log = FrameTransforms.DESCRIPTOR.full_name, SceneUpdate.DESCRIPTOR.full_name, Log.DESCRIPTOR.full_name
        if type_name == _IMAGE:
            out = [] if self.image_format in ("off", "raw") else [(f"foxglove/image/{rel}",
                                                                   CompressedImage.DESCRIPTOR.full_name)]
            return out + [(f"foxglove/calibration/{rel}", CameraCalibration.DESCRIPTOR.full_name),
                          (f"foxglove/tf/{rel}", tf)]
        if type_name == _JOINTS:
            return [(f"foxglove/tf/{rel}", tf)]
        if type_name in (_DETS, _TRUTH):
            return [(f"foxglove/tf/{rel}", tf), (f"foxglove/scene/{rel}", scene)]
        if type_name in (_SCORE, _EVENT, _RESULT, _STATUS):
            return [("foxglove/log", log)]
        return []

    def derive(self, key: str, type_name: str, log_ns: int, data: bytes,
               with_image: bool = True) -> list[tuple[str, Message]]:
        """Derived (topic, message) pairs for one recorded sample (may be empty). Decimation is
        :meth:`plan`'s job: call it first (samples it rejects should not be passed here)."""
        rel = self.rel(key)
        out: list[tuple[str, Message]] = []
        if type_name == _IMAGE:
            img = camera_pb2.CameraImage.FromString(data)
            arm = _arm_of(key, img.header.frame_id)
            if with_image and self.image_format != "off":
                m = image_message(img, self.image_format, self.jpeg_quality, log_ns)
                if m is not None:
                    out.append((f"foxglove/image/{rel}", m))
            intr = img.intrinsics.SerializeToString()
            prev = self._calib.get(key)
            if prev is None or prev[0] != intr or log_ns - prev[1] >= 1_000_000_000:
                cal = camera_calibration(img, log_ns)
                if cal is not None:
                    out.append((f"foxglove/calibration/{rel}", cal))
                    self._calib[key] = (intr, log_ns)
                tf = camera_transform(img, arm, log_ns)
                if tf is not None:
                    out.append((f"foxglove/tf/{rel}", tf))
        elif type_name == _JOINTS:
            js = robot_pb2.JointState.FromString(data)
            tfs = arm_transforms(js, _arm_of(key, js.header.frame_id), self.world, self.fk, log_ns)
            if tfs.transforms:
                out.append((f"foxglove/tf/{rel}", tfs))
        elif type_name == _DETS:
            d = perception_pb2.BlockDetections.FromString(data)
            arm = _arm_of(key, d.header.frame_id)
            out.append((f"foxglove/tf/{rel}", detections_transforms(d, arm, log_ns)))
            out.append((f"foxglove/scene/{rel}", detections_scene(d, arm, self.edge, log_ns)))
        elif type_name == _TRUTH:
            tr = sim_pb2.SimTruth.FromString(data)
            out.append((f"foxglove/tf/{rel}", truth_transforms(tr, log_ns)))
            out.append((f"foxglove/scene/{rel}", truth_scene(tr, self.edge, log_ns)))
        elif type_name == _SCORE:
            out.append(("foxglove/log", score_log(match_pb2.MatchScore.FromString(data), log_ns)))
        elif type_name == _EVENT:
            out.append(("foxglove/log", event_log(match_pb2.MatchEvent.FromString(data), log_ns)))
        elif type_name == _RESULT:
            cr = robot_pb2.CommandResult.FromString(data)
            out.append(("foxglove/log", command_result_log(cr, _arm_of(key), log_ns)))
        elif type_name == _STATUS:
            st = common_pb2.ServiceStatus.FromString(data)
            lg = status_log(st, self._status.get(key), log_ns)
            self._status[key] = st
            if lg is not None:
                out.append(("foxglove/log", lg))
        return out
