"""``rospy.Publisher`` and ``rospy.Subscriber`` for course solutions: the cell's topics under the
course's ROS names, and the script's own topics, on the bus.

A topic name resolves as in rospy (the node is in the root namespace): ``x`` and ``/x`` are ``/x``,
``~x`` is ``/<node>/x`` (the ``init_node`` name); a name ROS would refuse raises ``ValueError``.

**The cell's topics** (:data:`CELL_TOPICS`, read only): the names the course's ROS graph
(MEAM520/meam520_labs on panda_simulator, franka_ros_interface on the real arm) published, made
from the bus messages of the script's team:

- ``/joint_states`` and ``/panda_simulator/custom_franka_state_controller/joint_states`` (the
  relay of it the course's ``ArmController`` read): ``sensor_msgs/JointState`` of all nine joints
  in the order Gazebo's ``joint_state_controller`` gave them (by name: ``panda_finger_joint1``,
  ``panda_finger_joint2``, ``panda_joint1`` .. ``panda_joint7``), at its 100 Hz of bus time
  (:data:`JOINT_STATES_HZ`), from ``robot/<team>/joint_state`` (position rad, velocity rad/s,
  effort: the estimated external torque, N m) and the newest ``gripper_state`` (each finger half
  the opening, m; half the opening rate, m/s; the grasp force, N). ``header.stamp`` is the
  reading's bus time.
- ``/franka_ros_interface/custom_franka_state_controller/joint_states`` (the real arm's name): the
  seven arm joints ``panda_joint1`` .. ``panda_joint7``, 100 Hz; ``/franka_gripper/joint_states``:
  the two fingers, at each gripper state (50 Hz).
- ``/image_raw`` and ``/camera_info`` (the arm camera of the course's Gazebo world; on the real
  arm ``/camera/image_raw`` and ``/camera/camera_info``, which are the same here):
  ``sensor_msgs/Image`` (``rgb8``, 800 x 448; a JPEG or PNG frame on the bus is decoded to
  ``rgb8``) and ``sensor_msgs/CameraInfo`` (``plumb_bob``, ``K`` / ``P`` from the frame's
  intrinsics) per ``robot/<team>/camera/image`` frame, ``frame_id`` ``camera`` (tf's optical frame).
- ``/depth/color/image_raw`` and ``/depth/depth/image_raw``: the fixed middle camera
  (``sim/mid/image`` ``rgb8``, ``sim/mid/depth`` ``32FC1`` in m), rendered while subscribed.

A ``Subscriber`` on one of them needs its ``data_class`` (else
:class:`~pickbus.course.UnsupportedCall` naming it); a ``Publisher`` on one raises
:class:`~pickbus.course.CourseError` (the script reads the cell, it commands the arm through
``ArmController``). The course's other names (:data:`COURSE_NAMES`: ``/gazebo/...``, ``/tf``,
``/block_detections``, ``/panda_simulator/...`` ...) raise ``UnsupportedCall`` naming the call, the
topic and what to use instead.

**The script's own topics**: any other name, on ``strategy/<team>/ros/<name>``
(:data:`pickbus.bus.keys.STRATEGY_ROS`: ``/vis/trace`` is ``pickbus/<cell>/strategy/<team>/ros/vis/trace``)
as ``pickbus.v1.RosMessage`` (the ROS type and the message as JSON: :func:`to_json` /
:func:`from_json`), so a recording has them with their schema (Foxglove shows them). The ``data_class`` is one of the
layer's messages (:mod:`pickbus.course.ros_msgs`: ``std_msgs``, ``geometry_msgs``,
``sensor_msgs``). A ``Subscriber`` on such a name gets what the script publishes there (a thread
talking to another); a message of another ROS type on it is dropped and counted
(``rospy_wrong_type``). ``latch=True`` hands the last message to a later ``Subscriber`` of this
process.

**Callbacks** run as rospy's: ``callback(msg)``, or ``callback(msg, callback_args)``, in order, on
one thread per ``Subscriber``. That thread waits on the bus clock for the subscription's messages
(:meth:`pickbus.bus.clock.BusClock.wait`) and is a script thread: under ``--clock lockstep`` it is
a registered participant of the barrier (sim time stands still while a callback runs, so a match
stays a function of its seed), and the script's ``time`` / ``threading`` waits in a callback are on
the bus clock. Before ENTER under lockstep the joint-state topics also get the held world's
state (read past the barrier, stamped 0:
:meth:`pickbus.course.session.CourseSession.add_preview_listener`), so a script that waits for
the arm's state before its prompt runs as in the course. ``queue_size`` is rospy's: the newest
that many messages are kept, older ones dropped (counted ``dropped`` and ``rospy_dropped``);
``None`` (rospy: unbounded) keeps
:data:`UNBOUNDED_QUEUE`. A callback that raises is printed (``bad callback``, as rospy logs it) and
counted (``errors``, ``rospy_callback_error``); the next message is delivered all the same.
``unregister()`` ends both; so does the process's shutdown.
"""

from __future__ import annotations

import collections
import re
import threading
import traceback
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
from google.protobuf.message import Message

from pickbus.bus import keys
from pickbus.bus.keys import KeySpec
from pickbus.bus.node import Subscriber as BusSubscriber
from pickbus.course import CourseError, UnsupportedCall, lifecycle
from pickbus.course import ros_msgs as msgs
from pickbus.course.camera_demand import CameraStream
from pickbus.course.frames import raw_frame_size
from pickbus.course.ros_json import class_name, from_json, to_json
from pickbus.course.rospy_api import ROSException, Time, logerr, node_name
from pickbus.course.session import CourseSession, session
from pickbus.v1 import camera_pb2, common_pb2, course_pb2, robot_pb2

__all__ = ["Publisher", "Subscriber", "CellTopic", "CELL_TOPICS", "COURSE_NAMES", "ARM_JOINTS", "FINGER_JOINTS",
           "SIM_JOINTS", "JOINT_STATES_HZ", "UNBOUNDED_QUEUE", "resolve_name", "own_topic", "to_json", "from_json",
           "joint_state_message", "finger_state_message", "image_message", "camera_info_message"]

#: the arm's joints and the hand's fingers, as sensor_msgs/JointState names them
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("panda_finger_joint1", "panda_finger_joint2")
#: the joints of the course's ``/joint_states``: Gazebo's joint_state_controller lists its hardware
#: interface's joints, which it keeps sorted by name (the fingers first)
SIM_JOINTS = tuple(sorted(FINGER_JOINTS + ARM_JOINTS))
#: the course's joint_state_controller rate (panda_simulator's panda_sim_controllers.yaml), Hz of bus time
JOINT_STATES_HZ = 100.0
#: how many messages a ``queue_size=None`` subscriber keeps (rospy: unbounded), oldest dropped first
UNBOUNDED_QUEUE = 100
#: the frame of the arm camera's images (tf's name for the optical frame, :mod:`pickbus.course.tf_api`)
CAMERA_FRAME = "camera"

_LEGAL = re.compile(r"[A-Za-z~/][A-Za-z0-9_/]*")
_CLASSES: frozenset[type] = frozenset(c for pkg in msgs.PACKAGES.values() for c in pkg.values())


# -- names -------------------------------------------------------------------------------------------
def resolve_name(name: str) -> str:
    """rospy's resolution of a topic name: ``x`` and ``/x`` are ``/x``, ``~x`` is ``/<node>/x``,
    repeated ``/`` collapsed; ValueError for a name ROS would not take (letters, digits, ``_`` and
    ``/``, starting with a letter, ``/`` or ``~``)."""
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"topic name {name!r} is not a non-empty string")
    n = name.strip()
    if not _LEGAL.fullmatch(n) or "~" in n[1:]:
        raise ValueError(f"topic name {name!r} is not a legal ROS name (letters, digits, _ and /, starting with "
                         "a letter, / or ~)")
    if n.startswith("~"):
        n = f"{node_name()}/{n[1:]}"
    chunks = [c for c in n.split("/") if c]
    if not chunks:
        raise ValueError(f"topic name {name!r} names no topic")
    return "/" + "/".join(chunks)


def own_topic(name: str) -> str:
    """The ``{topic}`` of a script's own resolved topic name on :data:`~pickbus.bus.keys.STRATEGY_ROS`
    (``/vis/trace`` -> ``vis/trace``)."""
    return name.lstrip("/")


# -- the cell's topics -------------------------------------------------------------------------------
def _header(h: common_pb2.Header, frame_id: str = "") -> msgs.Header:
    return msgs.Header(seq=int(h.seq), stamp=Time(0, int(h.stamp_ns)), frame_id=frame_id)


def joint_state_message(js: robot_pb2.JointState, gripper: robot_pb2.GripperState | None,
                        names: tuple[str, ...] = SIM_JOINTS) -> msgs.JointState | None:
    """The ``sensor_msgs/JointState`` of the joints ``names`` (of :data:`ARM_JOINTS` and
    :data:`FINGER_JOINTS`) from a bus joint state (7 values: rad, rad/s, external torque N m; zeros
    where a list is missing) and the gripper state (each finger half the opening, m; None: 0);
    None if the reading has not 7 positions."""
    n = len(ARM_JOINTS)
    if len(js.position) != n:
        return None
    dq = list(js.velocity) if len(js.velocity) == n else [0.0] * n
    tau = list(js.effort_ext) if len(js.effort_ext) == n else [0.0] * n
    values = {j: (float(js.position[i]), float(dq[i]), float(tau[i])) for i, j in enumerate(ARM_JOINTS)}
    finger = ((gripper.width / 2.0, gripper.speed / 2.0, gripper.force) if gripper is not None else (0.0, 0.0, 0.0))
    values.update({j: (float(finger[0]), float(finger[1]), float(finger[2])) for j in FINGER_JOINTS})
    return msgs.JointState(header=_header(js.header), name=list(names), position=[values[j][0] for j in names],
                           velocity=[values[j][1] for j in names], effort=[values[j][2] for j in names])


def finger_state_message(g: robot_pb2.GripperState) -> msgs.JointState:
    """``/franka_gripper/joint_states``: each finger half the opening (m), half its rate (m/s), the
    grasp force (N)."""
    return msgs.JointState(header=_header(g.header), name=list(FINGER_JOINTS), position=[g.width / 2.0] * 2,
                           velocity=[g.speed / 2.0] * 2, effort=[g.force] * 2)


def image_message(img: camera_pb2.CameraImage, frame_id: str) -> msgs.Image | None:
    """A bus frame as ``sensor_msgs/Image``: RGB8 -> ``rgb8``, DEPTH_32FC1 -> ``32FC1`` (m, little
    endian), JPEG / PNG decoded to ``rgb8``; None for a frame whose data does not fit its size."""
    E = camera_pb2.CameraImage
    w, h = int(img.width), int(img.height)
    if w <= 0 or h <= 0:
        return None
    header = _header(img.header, frame_id)
    if img.encoding in (E.JPEG, E.PNG):
        import cv2   # the course extra's opencv (only a compressed camera needs it)

        bgr = cv2.imdecode(np.frombuffer(img.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape[:2] != (h, w):
            return None
        return msgs.Image(header=header, height=h, width=w, encoding="rgb8", is_bigendian=0, step=w * 3,
                          data=np.ascontiguousarray(bgr[:, :, ::-1]).tobytes())
    kinds = {E.RGB8: ("rgb8", 3), E.DEPTH_32FC1: ("32FC1", 4)}
    if img.encoding not in kinds:
        return None
    enc, px = kinds[img.encoding]
    size = raw_frame_size(img, img.encoding, px)
    if size is None:
        return None
    step = size[2]
    return msgs.Image(header=header, height=h, width=w, encoding=enc, is_bigendian=0, step=step, data=img.data)


def camera_info_message(img: camera_pb2.CameraImage, frame_id: str) -> msgs.CameraInfo | None:
    """A bus frame's calibration as ``sensor_msgs/CameraInfo``: ``plumb_bob`` (its distortion, else
    zeros as Gazebo's camera gives), ``K`` and ``P`` from the intrinsics (px), ``R`` identity; None
    without intrinsics."""
    k = img.intrinsics
    w, h = int(k.width or img.width), int(k.height or img.height)
    if k.fx <= 0 or k.fy <= 0 or w <= 0 or h <= 0:
        return None
    fx, fy, cx, cy = float(k.fx), float(k.fy), float(k.cx), float(k.cy)
    return msgs.CameraInfo(header=_header(img.header, frame_id), height=h, width=w, distortion_model="plumb_bob",
                           D=[float(d) for d in k.distortion] or [0.0] * 5,
                           K=[fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0], R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                           P=[fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0])


@dataclass(frozen=True)
class CellTopic:
    """One of the course's ROS names the cell carries (read only): its ROS type, the key-table row
    it is made from, and how (``convert(bus message, aux)``; None: the message is not convertible)."""

    name: str
    data_class: type
    row: KeySpec
    bus_cls: type[Message]
    convert: Callable[[Any, Any], Any]
    what: str
    arm: bool = True               # the row is the team's (``{arm}``)
    rate_hz: float | None = None   # at most this many messages per bus second (the course's rate); None: each
    with_gripper: bool = False     # aux: the session's newest gripper state when the message arrives


def _sim_joints(m: robot_pb2.JointState, g: robot_pb2.GripperState | None) -> msgs.JointState | None:
    return joint_state_message(m, g, SIM_JOINTS)


def _arm_joints(m: robot_pb2.JointState, _: object) -> msgs.JointState | None:
    return joint_state_message(m, None, ARM_JOINTS)


def _fingers(m: robot_pb2.GripperState, _: object) -> msgs.JointState:
    return finger_state_message(m)


def _arm_image(m: camera_pb2.CameraImage, _: object) -> msgs.Image | None:
    return image_message(m, CAMERA_FRAME)


def _arm_info(m: camera_pb2.CameraImage, _: object) -> msgs.CameraInfo | None:
    return camera_info_message(m, CAMERA_FRAME)


def _mid_image(m: camera_pb2.CameraImage, _: object) -> msgs.Image | None:
    return image_message(m, m.header.frame_id)


_IMG = camera_pb2.CameraImage
_JOINTS_WHAT = "the arm's and fingers' joint states"
#: the course's ROS names the cell carries, by resolved name
CELL_TOPICS: dict[str, CellTopic] = {t.name: t for t in (
    CellTopic("/joint_states", msgs.JointState, keys.JOINT_STATE, robot_pb2.JointState, _sim_joints,
              _JOINTS_WHAT, rate_hz=JOINT_STATES_HZ, with_gripper=True),
    CellTopic("/panda_simulator/custom_franka_state_controller/joint_states", msgs.JointState, keys.JOINT_STATE,
              robot_pb2.JointState, _sim_joints, _JOINTS_WHAT, rate_hz=JOINT_STATES_HZ, with_gripper=True),
    CellTopic("/franka_ros_interface/custom_franka_state_controller/joint_states", msgs.JointState,
              keys.JOINT_STATE, robot_pb2.JointState, _arm_joints, "the arm's joint states",
              rate_hz=JOINT_STATES_HZ),
    CellTopic("/franka_gripper/joint_states", msgs.JointState, keys.GRIPPER_STATE, robot_pb2.GripperState, _fingers,
              "the fingers' joint states"),
    CellTopic("/image_raw", msgs.Image, keys.CAMERA_IMAGE, _IMG, _arm_image, "the arm camera's image"),
    CellTopic("/camera_info", msgs.CameraInfo, keys.CAMERA_IMAGE, _IMG, _arm_info, "the arm camera's calibration"),
    CellTopic("/camera/image_raw", msgs.Image, keys.CAMERA_IMAGE, _IMG, _arm_image, "the arm camera's image"),
    CellTopic("/camera/camera_info", msgs.CameraInfo, keys.CAMERA_IMAGE, _IMG, _arm_info,
              "the arm camera's calibration"),
    CellTopic("/depth/color/image_raw", msgs.Image, keys.MID_IMAGE, _IMG, _mid_image,
              "the middle camera's colour image", arm=False),
    CellTopic("/depth/depth/image_raw", msgs.Image, keys.MID_DEPTH, _IMG, _mid_image,
              "the middle camera's depth image", arm=False),
)}

_DETECTIONS = "ObjectDetector.get_detections()"
#: the course's other ROS names (a name or a namespace of them) -> what a script uses instead: not
#: the script's own, and not carried by the cell
COURSE_NAMES: dict[str, str] = {
    "/gazebo": _DETECTIONS, "/block_detections": _DETECTIONS, "/tag_detections": _DETECTIONS,
    "/center_tag_detection": _DETECTIONS,
    "/tf": "tf.TransformListener / tf.TransformBroadcaster", "/tf_static": "tf.TransformListener",
    "/clock": "rospy.get_time() / rospy.Time.now() (bus time)",
    "/panda_simulator": "ArmController", "/franka_ros_interface": "ArmController",
    "/franka_gripper": "ArmController's gripper calls", "/joint_states_desired": "ArmController",
    "/turntable": "ObjectDetector (the world turns the turntable)",
    "/camera": "the cell's /image_raw and /camera_info", "/depth": "ObjectDetector.get_mid_rgb() / get_mid_depth()",
    "/rosout": "rospy.loginfo ...", "/rosout_agg": "rospy.loginfo ...",
}


def _course_name(name: str) -> str | None:
    """What to use instead of the course name ``name`` (its longest namespace in :data:`COURSE_NAMES`),
    or None for a name of the script's own."""
    best = ""
    for p in COURSE_NAMES:
        if (name == p or name.startswith(p + "/")) and len(p) > len(best):
            best = p
    return COURSE_NAMES[best] if best else None


def _cell_list() -> str:
    return ", ".join(CELL_TOPICS)


def _check_class(call: str, name: str, data_class: Any) -> None:
    if data_class not in _CLASSES:
        raise UnsupportedCall(f"{call}({name!r}, {class_name(data_class)}): {class_name(data_class)} is not a "
                              "message class of the pickbus course layer (std_msgs.msg, geometry_msgs.msg, "
                              "sensor_msgs.msg of pickbus.course.ros_msgs)")


_latched_lock = threading.Lock()
_latched: dict[str, course_pb2.RosMessage] = {}   # resolved name -> the last message of a latched publisher


# -- rospy.Publisher --------------------------------------------------------------------------------
class Publisher:
    """``rospy.Publisher(name, data_class, queue_size=..., latch=...)`` on a topic of the script's
    own (see the module doc); ``publish(msg)`` (or the message's fields, as rospy takes them),
    ``get_num_connections()``, ``unregister()``. ``queue_size`` is accepted: a publish goes out at once."""

    def __init__(self, name: str, data_class: type, subscriber_listener: Any = None, tcp_nodelay: bool = False,
                 latch: bool = False, headers: Any = None, queue_size: int | None = None) -> None:
        self.name = self.resolved_name = resolve_name(name)
        cell = CELL_TOPICS.get(self.name)
        if cell is not None:
            raise CourseError(f"rospy.Publisher({self.name!r}): {self.name} is the cell's topic ({cell.what}); a "
                              "course script only reads it (rospy.Subscriber) and commands the arm through "
                              "ArmController")
        hint = _course_name(self.name)
        if hint is not None:
            raise UnsupportedCall(f"rospy.Publisher is not supported for topic {self.name!r}: a name of the course's "
                                  f"ROS graph the pickbus cell does not take from a script (use {hint})")
        _check_class("rospy.Publisher", self.name, data_class)
        self.data_class = data_class
        self.type = class_name(data_class)
        self.latch = bool(latch)
        self._s: CourseSession = session()
        self._pub = self._s.node.publisher(keys.STRATEGY_ROS, course_pb2.RosMessage, arm=self._s.team,
                                           topic=own_topic(self.name))
        #: the bus key the messages go to
        self.key = self._pub.key
        self._lock = threading.Lock()
        self._seq = 0
        self._closed = False

    def _message(self, args: tuple[Any, ...], kwargs: dict[str, Any]) -> Any:
        if len(args) == 1 and not kwargs and isinstance(args[0], self.data_class):
            return args[0]
        if len(args) == 1 and not kwargs and getattr(type(args[0]), "_type", None) is not None:
            raise ROSException(f"{self.name} carries {self.type}, not {class_name(type(args[0]))}")
        try:
            return self.data_class(*args, **kwargs)
        except TypeError as exc:
            raise ROSException(f"cannot make a {self.type} of {args!r} {kwargs!r} for {self.name}: {exc}") from None

    def publish(self, *args: Any, **kwargs: Any) -> None:
        """Publish a message (a ``data_class`` instance, or its fields); its ``header.seq``, if it
        has a header, is set as rospy sets it. ROSException after :meth:`unregister` or for a
        message that is not of the topic's type."""
        if self._closed:
            raise ROSException(f"publish() to an unregistered topic {self.name}")
        msg = self._message(args, kwargs)
        with self._lock:
            self._seq += 1
            header = getattr(msg, "header", None)
            if isinstance(header, msgs.Header):
                header.seq = self._seq
            out = course_pb2.RosMessage(type=self.type, json=to_json(msg))
            if isinstance(header, msgs.Header):
                out.header.frame_id = str(header.frame_id)
            self._pub.put(out)
            if self.latch:
                with _latched_lock:
                    _latched[self.name] = out

    def get_num_connections(self) -> int:
        """1 while a subscriber of this topic is on the bus (this process's too), else 0."""
        return 0 if self._closed else int(self._pub.has_subscribers())

    def unregister(self) -> None:
        """Stop publishing (a later :meth:`publish` raises)."""
        if self._closed:
            return
        self._closed = True
        try:
            self._pub.undeclare()
        except Exception:  # a closing session
            pass


# -- rospy.Subscriber ---------------------------------------------------------------------------------
class Subscriber:
    """``rospy.Subscriber(name, data_class, callback=None, callback_args=None, queue_size=None)`` on a
    cell topic or a topic of the script's own (see the module doc). ``received`` (messages taken),
    ``dropped`` (pushed out of the queue), ``rejected`` (not convertible or of another type),
    ``errors`` (callbacks that raised); ``get_num_connections()``, ``unregister()``."""

    def __init__(self, name: str, data_class: type, callback: Callable[..., object] | None = None,
                 callback_args: Any = None, queue_size: int | None = None, buff_size: int = 65536,
                 tcp_nodelay: bool = False) -> None:
        self.name = self.resolved_name = resolve_name(name)
        cell = CELL_TOPICS.get(self.name)
        if cell is None:
            hint = _course_name(self.name)
            if hint is not None:
                raise UnsupportedCall(f"rospy.Subscriber is not supported for topic {self.name!r}: a name of the "
                                      f"course's ROS graph the pickbus cell does not carry (use {hint}; the cell "
                                      f"carries {_cell_list()})")
            _check_class("rospy.Subscriber", self.name, data_class)
        elif data_class is not cell.data_class:
            raise UnsupportedCall(f"rospy.Subscriber({self.name!r}, {class_name(data_class)}): the cell's "
                                  f"{self.name} carries {class_name(cell.data_class)} ({cell.what}), not "
                                  f"{class_name(data_class)}")
        if callback is not None and not callable(callback):
            raise TypeError(f"rospy.Subscriber({self.name!r}): callback {callback!r} is not callable")
        self.data_class = data_class
        self.type = class_name(data_class)
        self.callback = callback
        self.callback_args = callback_args
        self._cell = cell
        self._bound = int(queue_size) if queue_size is not None and int(queue_size) > 0 else UNBOUNDED_QUEUE
        self._period_ns = int(round(1e9 / cell.rate_hz)) if cell is not None and cell.rate_hz else 0
        self._next_ns: int | None = None
        self._queue: collections.deque[tuple[Message, Any]] = collections.deque()
        self._closed = False
        self.received = self.dropped = self.rejected = self.errors = 0
        self._s: CourseSession = session()
        node = self._s.node
        self._cond = node.clock.cond
        self._bus: BusSubscriber[Any]
        self._stream: CameraStream | None = None
        if cell is None:
            self._bus = node.subscribe(keys.STRATEGY_ROS, course_pb2.RosMessage, self._on_bus, arm=self._s.team,
                                            topic=own_topic(self.name))
        else:
            self._bus = node.subscribe(cell.row, cell.bus_cls, self._on_bus, arm=self._s.team if cell.arm else None)
            if cell.row is keys.CAMERA_IMAGE:   # the arm camera renders on demand: every frame, while subscribed
                self._stream = CameraStream(self._s)
            if cell.row in (keys.JOINT_STATE, keys.GRIPPER_STATE):   # lockstep: the held world before ENTER too
                self._s.add_preview_listener(cell.row, self._on_preview)
        #: the bus key the messages come from
        self.key: str = self._bus.key
        if cell is None:
            with _latched_lock:
                latched = _latched.get(self.name)
            if latched is not None:
                self._on_bus(latched)
        self._thread: threading.Thread | None = None
        if callback is not None:
            self._thread = node.spawn(f"rospy:{self.name}", self._dispatch)
        lifecycle.on_shutdown(self.unregister)

    # -- the delivering thread (Zenoh's, or the lockstep release): decimate and queue ----------------
    def _on_bus(self, m: Message) -> None:
        if self._stream is not None:
            self._stream.seen(int(getattr(m, "header").stamp_ns))
        if self.callback is None:
            self.received += 1
            return
        cell = self._cell
        with self._cond:
            if self._closed:
                return
            if self._period_ns:
                stamp = int(getattr(m, "header").stamp_ns)
                nxt = self._next_ns
                if nxt is not None and stamp < nxt and nxt - stamp <= 2 * self._period_ns:
                    return   # the course's topic is slower than the bus's (a clock restart re-arms it)
                self._next_ns = (stamp // self._period_ns + 1) * self._period_ns
            aux = self._s.gripper_state() if cell is not None and cell.with_gripper else None
            self.received += 1
            if len(self._queue) >= self._bound:
                self._queue.popleft()
                self.dropped += 1
                self._s.node.counters.inc("rospy_dropped")
            self._queue.append((m, aux))
            self._cond.notify_all()

    def _on_preview(self, m: Message) -> None:
        """(lockstep, before the start) A state of the held world, read past the barrier; none once
        the first release came (from then on the releases deliver)."""
        if self._s.node.clock.source != "sim":
            self._on_bus(m)

    # -- the subscriber's thread: convert and call back, in order --------------------------------------
    def _dispatch(self) -> None:
        """(a registered thread under lockstep) Wait on the bus clock for queued messages, then hand
        each to the callback, oldest first."""
        from pickbus.course import script_threads   # its waits are the script's: on the bus clock

        script_threads.adopt_thread()
        clock = self._s.node.clock
        try:
            while True:
                with clock.cond:
                    clock.wait(lambda: self._closed or bool(self._queue), on=(self.key,))
                    if self._closed or clock.closed:
                        return
                    batch = list(self._queue)
                    self._queue.clear()
                for m, aux in batch:
                    if self._closed:
                        return
                    self._handle(m, aux)
        finally:
            script_threads.disown_thread()

    def _convert(self, m: Message, aux: Any) -> Any:
        """The ROS message of a bus message, or None (counted) if it is not one of this topic."""
        node = self._s.node
        try:
            if self._cell is not None:
                out = self._cell.convert(m, aux)
            else:
                assert isinstance(m, course_pb2.RosMessage)
                if m.type != self.type:
                    node.counters.inc("rospy_wrong_type")
                    node.ratelog.warning(f"rospy:{self.name}:type", "dropped message of another type",
                                         topic=self.name, got=m.type, want=self.type)
                    return None
                out = from_json(self.data_class, m.json)
        except Exception as exc:  # a malformed message must not stop the subscriber
            node.ratelog.warning(f"rospy:{self.name}:decode", "dropped message", topic=self.name, error=repr(exc))
            out = None
        if out is None:
            node.counters.inc("rospy_rejected")
        return out

    def _handle(self, m: Message, aux: Any) -> None:
        out = self._convert(m, aux)
        if out is None:
            self.rejected += 1
            return
        cb = self.callback
        if cb is None:
            return
        try:
            if self.callback_args is not None:
                cb(out, self.callback_args)
            else:
                cb(out)
        except Exception:  # as rospy: logged, and the next message comes all the same
            self.errors += 1
            self._s.node.counters.inc("rospy_callback_error")
            logerr("bad callback: %s\n%s", cb, traceback.format_exc())

    def get_num_connections(self) -> int:
        """1 once a message of the topic has come (its publisher is there), else 0."""
        return 0 if self._closed or self.received == 0 else 1

    def unregister(self) -> None:
        """Stop: no callback starts after this returns (one that runs finishes)."""
        with self._cond:
            if self._closed:
                return
            self._closed = True
            self._queue.clear()
            self._cond.notify_all()
        if self._stream is not None:
            self._stream.close()
        try:
            self._bus.undeclare()
        except Exception:  # a closing session
            pass
