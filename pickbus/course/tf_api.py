"""ROS 1's ``tf`` for course solutions: the cell's frames, the script's own frames, and the bus.

Frames (:data:`CELL_FRAMES`): ``world``; the team's arm base ``base`` (= ``panda_link0``);
``panda_link1`` .. ``panda_link7``; ``panda_link8`` (= ``flange``); ``panda_hand`` (the flange
turned by the hand's yaw); the end effector ``endeffector`` (= ``end_effector``, ``panda_EE``,
``panda_hand_tcp``, ``tcp``: the hand's tool centre point, the course's FK end effector); the
arm camera's optical frame ``camera`` (= ``camera_optical_frame``, ``camera_color_optical_frame``).
They are computed from the team's joint state (the reading at the asked time, the newest for
``rospy.Time(0)``) with :func:`pickbus.kin.fk.fk_frames`, the world config's base pose
(``T_world_base``) and camera extrinsics (``T_ee_camera``). A leading ``/`` is ignored. On the bus
and in Foxglove the frames have pickbus's names (``world``, ``<team>/panda_link0`` ...,
``<team>/tcp``, ``<team>/camera``; a script's own frame ``<team>/<name>``).

- :class:`TransformBroadcaster`: ``sendTransform(translation, rotation [x, y, z, w], time, child,
  parent)`` and ``sendTransformMessage(TransformStamped)`` record the frame for this process's
  listeners and publish it as ``foxglove.FrameTransforms`` on ``strategy/<team>/tf``
  (:data:`pickbus.bus.keys.STRATEGY_TF`), so Foxglove shows it with the cell's frames.
- :class:`TransformListener` (and :class:`Transformer` / ``TransformerROS``):
  ``lookupTransform(target, source, time)`` gives ``(translation [x, y, z] m, rotation [x, y, z,
  w])``, the pose of ``source`` in ``target``; ``waitForTransform``, ``canTransform``,
  ``frameExists``, ``getFrameStrings``, ``getLatestCommonTime``, ``transformPoint``,
  ``transformPose``, ``fromTranslationRotation``, ``asMatrix``, ``setTransform``. Unknown frames
  raise :class:`LookupException` (a :class:`~pickbus.course.CourseError`) naming the known ones.

Anything else of ``tf`` raises :class:`~pickbus.course.UnsupportedCall` naming the call.
"""

from __future__ import annotations

import threading
from typing import Any, Callable, Sequence

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion as FgQuaternion
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3 as FgVector3
from google.protobuf.timestamp_pb2 import Timestamp
from numpy.typing import ArrayLike

from pickbus.course import CourseError, UnsupportedCall
from pickbus.course import ros_msgs as msgs
from pickbus.course.rospy_api import Duration, Time
from pickbus.geometry import FloatArray, make_pose, matrix_from_quat, quat_from_matrix, rot_z
from pickbus.kin.fk import FLANGE, TCP, fk_frames
from pickbus.kin.panda import PandaModel

__all__ = ["TransformException", "LookupException", "ConnectivityException", "ExtrapolationException",
           "CELL_FRAMES", "CellFrames", "Transformer", "TransformerROS", "TransformListener", "TransformBroadcaster",
           "canonical_frame", "matrix_from", "translation_rotation", "unsupported", "reset"]


class TransformException(CourseError):
    """``tf.Exception``: a transform cannot be given."""


class LookupException(TransformException):
    """A frame is not known."""


class ConnectivityException(TransformException):
    """The frames are not connected (a loop among the script's frames)."""


class ExtrapolationException(TransformException):
    """No reading at the asked time (no joint state yet)."""


#: course (ROS) frame name -> pickbus's frame name pattern ({team} is the arm)
CELL_FRAMES: dict[str, str] = {
    "world": "world", "map": "world",
    "base": "{team}/panda_link0", "panda_link0": "{team}/panda_link0",
    **{f"panda_link{i}": f"{{team}}/panda_link{i}" for i in range(1, 8)},
    "panda_link8": "{team}/flange", "flange": "{team}/flange",
    "panda_hand": "{team}/panda_hand",
    "endeffector": "{team}/tcp", "end_effector": "{team}/tcp", "panda_EE": "{team}/tcp",
    "panda_hand_tcp": "{team}/tcp", "tcp": "{team}/tcp",
    "camera": "{team}/camera", "camera_optical_frame": "{team}/camera", "camera_color_optical_frame": "{team}/camera",
}


def canonical_frame(name: str, team: str) -> str:
    """pickbus's name of frame ``name`` (a course name of :data:`CELL_FRAMES`, or the script's own:
    ``<team>/<name>``; a name already starting with ``<team>/`` or ``world`` is kept)."""
    n = str(name).strip().lstrip("/")
    if not n:
        raise LookupException("an empty frame name")
    if n in CELL_FRAMES:
        return CELL_FRAMES[n].format(team=team)
    if n == "world" or n.startswith(f"{team}/"):
        return n
    return f"{team}/{n}"


def matrix_from(translation: ArrayLike, rotation: ArrayLike) -> FloatArray:
    """4x4 from a translation ``[x, y, z]`` (m) and a rotation ``[x, y, z, w]`` (normalised here)."""
    t = np.asarray(translation, dtype=float).reshape(-1)
    r = np.asarray(rotation, dtype=float).reshape(-1)
    if t.shape != (3,) or r.shape != (4,) or not np.all(np.isfinite(t)) or not np.all(np.isfinite(r)):
        raise TransformException(f"a transform needs a translation [x, y, z] and a rotation [x, y, z, w], "
                                 f"got {t.tolist()!r}, {r.tolist()!r}")
    n = float(np.linalg.norm(r))
    if n < 1e-9:
        raise TransformException(f"rotation {r.tolist()!r} is not a quaternion (norm 0)")
    return make_pose(matrix_from_quat(r / n), t)


def translation_rotation(T: FloatArray) -> tuple[list[float], list[float]]:
    """``(translation [x, y, z], rotation [x, y, z, w])`` of a 4x4, as ``lookupTransform`` gives it."""
    return [float(v) for v in T[:3, 3]], [float(v) for v in quat_from_matrix(T[:3, :3])]


class CellFrames:
    """The cell's frames for one team (``T_world_frame`` by pickbus name) at a joint reading.

    ``q_at(t_s)``: the team's joint reading (rad, (7,)) at bus time ``t_s`` (None: the newest), or
    None when there is none."""

    def __init__(self, team: str, model: PandaModel, T_world_base: FloatArray, T_ee_camera: FloatArray,
                 q_at: Callable[[float | None], FloatArray | None]) -> None:
        self.team = team
        self.model = model
        self.T_world_base = np.asarray(T_world_base, dtype=float)
        self.T_ee_camera = np.asarray(T_ee_camera, dtype=float)
        self._q_at = q_at
        self.names = frozenset(p.format(team=team) for p in CELL_FRAMES.values())

    def at(self, t_s: float | None) -> dict[str, FloatArray]:
        """Every cell frame at bus time ``t_s`` (None: the newest reading); ExtrapolationException
        when the arm has given no reading yet."""
        q = self._q_at(t_s)
        if q is None:
            raise ExtrapolationException(f"no joint state of the {self.team} arm yet (is the sim running?)")
        f = fk_frames(q, self.model)
        B = self.T_world_base
        team = self.team
        out = {"world": np.eye(4), f"{team}/panda_link0": B.copy()}
        for i in range(7):
            out[f"{team}/panda_link{i + 1}"] = B @ f[i]
        out[f"{team}/flange"] = B @ f[FLANGE]
        out[f"{team}/panda_hand"] = B @ f[FLANGE] @ make_pose(rot_z(self.model.tcp_yaw_rad), (0.0, 0.0, 0.0))
        out[f"{team}/tcp"] = B @ f[TCP]
        out[f"{team}/camera"] = B @ f[TCP] @ self.T_ee_camera
        return out


def _time_s(time: Any) -> float | None:
    """A lookup's time as bus s, None for the newest (``rospy.Time(0)``, ``None`` or 0)."""
    if time is None:
        return None
    t = time.to_sec() if isinstance(time, Duration) else float(time)
    return None if t <= 0 else t


class _Store:
    """The script's own frames (this process): child -> (parent, T_parent_child), by pickbus name."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.edges: dict[str, tuple[str, FloatArray]] = {}

    def set(self, parent: str, child: str, T: FloatArray) -> None:
        if parent == child:
            raise TransformException(f"frame {child!r} cannot be its own parent")
        with self.lock:
            self.edges[child] = (parent, T)


_store = _Store()


def reset() -> None:
    """Forget the script's frames (tests)."""
    with _store.lock:
        _store.edges.clear()


class Transformer:
    """``tf.Transformer``: the cell's frames (when ``cell`` is given) and the frames set with
    :meth:`setTransform` or this process's :class:`TransformBroadcaster`."""

    def __init__(self, interpolating: bool = True, cache_time: Any = None, *, cell: CellFrames | None = None,
                 team: str | None = None) -> None:
        self._cell = cell
        self._team = team if team is not None else (cell.team if cell is not None else "red")

    def _cell_frames(self) -> CellFrames | None:
        return self._cell

    def _frame(self, name: str) -> str:
        return canonical_frame(name, self._team)

    def _resolve(self, frame: str, cell: dict[str, FloatArray] | None) -> FloatArray:
        """``T_world_frame`` by pickbus name."""
        chain: list[FloatArray] = []
        seen: set[str] = set()
        f = frame
        with _store.lock:
            edges = dict(_store.edges)
        while True:
            if cell is not None and f in cell:
                T = cell[f]
                break
            if f == "world":
                T = np.eye(4)
                break
            if f not in edges:
                raise LookupException(f"frame {frame!r} does not exist (known: {', '.join(self.getFrameStrings())})")
            if f in seen:
                raise ConnectivityException(f"frames {sorted(seen)} form a loop")
            seen.add(f)
            parent, T_pc = edges[f]
            chain.append(T_pc)
            f = parent
        for T_pc in reversed(chain):
            T = T @ T_pc
        return np.asarray(T)

    def _needs_cell(self, *frames: str) -> bool:
        c = self._cell_frames()
        return c is not None and any(self._grounded_in_cell(f, c.names) for f in frames)

    def _grounded_in_cell(self, frame: str, names: frozenset[str]) -> bool:
        with _store.lock:
            edges = dict(_store.edges)
        f, hops = frame, 0
        while hops <= len(edges):
            if f in names and f != "world":
                return True
            if f not in edges:
                return False
            f, hops = edges[f][0], hops + 1
        return False

    def lookup_matrix(self, target_frame: str, source_frame: str, time: Any = None) -> FloatArray:
        """``T_target_source`` (4x4): the pose of ``source_frame`` in ``target_frame``."""
        tgt, src = self._frame(target_frame), self._frame(source_frame)
        cell_frames = self._cell_frames()
        cell = cell_frames.at(_time_s(time)) if cell_frames is not None and self._needs_cell(tgt, src) else None
        return np.asarray(np.linalg.inv(self._resolve(tgt, cell)) @ self._resolve(src, cell))

    def lookupTransform(self, target_frame: str, source_frame: str, time: Any = None) -> tuple[list[float], list[float]]:
        """``(translation [x, y, z], rotation [x, y, z, w])`` of ``source_frame`` in ``target_frame``."""
        return translation_rotation(self.lookup_matrix(target_frame, source_frame, time))

    def canTransform(self, target_frame: str, source_frame: str, time: Any = None) -> bool:
        try:
            self.lookup_matrix(target_frame, source_frame, time)
            return True
        except TransformException:
            return False

    def waitForTransform(self, target_frame: str, source_frame: str, time: Any = None, timeout: Any = None,
                         polling_sleep_duration: Any = None) -> None:
        """Return when the transform can be given, waiting up to ``timeout`` (bus s) for the first
        joint state or a frame the script's broadcaster has yet to send; else the lookup's error."""
        limit = 0.0 if timeout is None else (timeout.to_sec() if isinstance(timeout, Duration) else float(timeout))
        step = 0.01
        waited = 0.0
        while True:
            try:
                self.lookup_matrix(target_frame, source_frame, time)
                return
            except TransformException:
                if waited >= limit:
                    raise
            from pickbus.course import rospy_api
            rospy_api.sleep(step)
            waited += step

    def frameExists(self, frame_id: str) -> bool:
        return self._frame(frame_id) in set(self._all_names())

    def _all_names(self) -> list[str]:
        c = self._cell_frames()
        with _store.lock:
            own = set(_store.edges) | {p for p, _ in _store.edges.values()}
        return sorted((set(c.names) if c is not None else {"world"}) | own)

    def getFrameStrings(self) -> list[str]:
        """Every frame known, by pickbus name."""
        return self._all_names()

    def getLatestCommonTime(self, source_frame: str, target_frame: str) -> Time:
        """The newest joint reading's time (``rospy.Time(0)`` when only the script's frames are involved)."""
        c = self._cell_frames()
        stamp = self._latest_stamp_s() if c is not None and self._needs_cell(self._frame(source_frame),
                                                                               self._frame(target_frame)) else 0.0
        return Time(stamp)

    def _latest_stamp_s(self) -> float:
        return 0.0

    def setTransform(self, transform: msgs.TransformStamped, authority: str = "default_authority") -> None:
        """Add the script's frame ``transform.child_frame_id`` in ``transform.header.frame_id``."""
        tr, rot = transform.transform.translation, transform.transform.rotation
        T = matrix_from((tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w))
        _store.set(self._frame(transform.header.frame_id), self._frame(transform.child_frame_id), T)

    def fromTranslationRotation(self, translation: ArrayLike, rotation: ArrayLike) -> FloatArray:
        """4x4 of ``translation`` and ``rotation`` ``[x, y, z, w]``."""
        return matrix_from(translation, rotation)

    def asMatrix(self, target_frame: str, hdr: msgs.Header) -> FloatArray:
        """4x4 ``T_target_<hdr.frame_id>`` at ``hdr.stamp``."""
        return self.lookup_matrix(target_frame, hdr.frame_id, hdr.stamp)

    def transformPoint(self, target_frame: str, ps: msgs.PointStamped) -> msgs.PointStamped:
        T = self.lookup_matrix(target_frame, ps.header.frame_id, ps.header.stamp)
        p = T @ np.array([ps.point.x, ps.point.y, ps.point.z, 1.0])
        return msgs.PointStamped(msgs.Header(ps.header.seq, ps.header.stamp, target_frame),
                                 msgs.Point(float(p[0]), float(p[1]), float(p[2])))

    def transformPose(self, target_frame: str, ps: msgs.PoseStamped) -> msgs.PoseStamped:
        T = self.lookup_matrix(target_frame, ps.header.frame_id, ps.header.stamp)
        o, p = ps.pose.orientation, ps.pose.position
        P = T @ matrix_from((p.x, p.y, p.z), (o.x, o.y, o.z, o.w))
        (x, y, z), (qx, qy, qz, qw) = translation_rotation(P)
        return msgs.PoseStamped(msgs.Header(ps.header.seq, ps.header.stamp, target_frame),
                                msgs.Pose(msgs.Point(x, y, z), msgs.Quaternion(qx, qy, qz, qw)))

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        raise UnsupportedCall(f"tf.{type(self).__name__}.{name} is not provided by the pickbus course layer "
                              f"(see pickbus/course/tf_api.py for what is)")


TransformerROS = Transformer


class TransformListener(Transformer):
    """``tf.TransformListener``: the cell's frames from the script's session (its team's joint
    state, the world config), and the script's own frames."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        from pickbus.course.session import session

        s = session()
        hist = s.history

        def q_at(t_s: float | None) -> FloatArray | None:
            if t_s is None:
                latest = hist.latest()
                return None if latest is None else latest.q
            return hist.q_at(t_s)

        self._hist = hist
        cell = CellFrames(s.team, s.model, s.world.T_world_base(s.team), s.world.T_ee_camera, q_at)
        super().__init__(cell=cell, team=s.team)

    def _latest_stamp_s(self) -> float:
        latest = self._hist.latest()
        return 0.0 if latest is None else latest.stamp_ns * 1e-9


def _stamp(ns: int) -> Timestamp:
    ns = max(0, int(ns))
    return Timestamp(seconds=ns // 1_000_000_000, nanos=ns % 1_000_000_000)


class TransformBroadcaster:
    """``tf.TransformBroadcaster``: the script's frames onto the bus (see the module doc)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        from pickbus.bus import keys
        from pickbus.course.session import session

        self._s = session()
        self._team = self._s.team
        self._pub = self._s.node.publisher(keys.STRATEGY_TF, FrameTransforms, arm=self._team)

    def sendTransform(self, translation: Any, rotation: Any = None, time: Any = None, child: str | None = None,
                      parent: str | None = None) -> None:
        """``sendTransform(translation [x, y, z], rotation [x, y, z, w], time, child, parent)``; a
        ``TransformStamped`` (or a list of them, as tf2's broadcaster takes) is sent as it is."""
        if isinstance(translation, msgs.TransformStamped) or (
                isinstance(translation, (list, tuple)) and translation
                and all(isinstance(t, msgs.TransformStamped) for t in translation)):
            self.sendTransformMessage(translation)
            return
        if child is None or parent is None:
            raise TransformException("sendTransform(translation, rotation, time, child, parent): child and parent "
                                     "frames are needed")
        T = matrix_from(translation, rotation)
        self._send([(parent, child, T, time)])

    def sendTransformMessage(self, transform: msgs.TransformStamped | Sequence[msgs.TransformStamped]) -> None:
        items = [transform] if isinstance(transform, msgs.TransformStamped) else list(transform)
        out = []
        for m in items:
            tr, rot = m.transform.translation, m.transform.rotation
            out.append((m.header.frame_id, m.child_frame_id,
                        matrix_from((tr.x, tr.y, tr.z), (rot.x, rot.y, rot.z, rot.w)), m.header.stamp))
        self._send(out)

    def _send(self, items: list[tuple[str, str, FloatArray, Any]]) -> None:
        now_ns = self._s.node.clock.now_ns()
        msg = FrameTransforms()
        for parent, child, T, time in items:
            p, c = canonical_frame(parent, self._team), canonical_frame(child, self._team)
            _store.set(p, c, T)
            t_s = _time_s(time)
            (x, y, z), (qx, qy, qz, qw) = translation_rotation(T)
            msg.transforms.append(FrameTransform(
                timestamp=_stamp(now_ns if t_s is None else int(round(t_s * 1e9))), parent_frame_id=p,
                child_frame_id=c, translation=FgVector3(x=x, y=y, z=z),
                rotation=FgQuaternion(x=qx, y=qy, z=qz, w=qw)))
        self._pub.put(msg)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        raise UnsupportedCall(f"tf.TransformBroadcaster.{name} is not provided by the pickbus course layer")


def unsupported(name: str) -> Any:
    """What ``tf.<name>`` gives when the layer lacks it: an error naming the call."""
    if name.startswith("__"):
        raise AttributeError(name)
    raise UnsupportedCall(f"tf.{name} is not provided by the pickbus course layer (it provides "
                          f"TransformListener, TransformBroadcaster, Transformer, TransformerROS, transformations "
                          f"and the exceptions)")


