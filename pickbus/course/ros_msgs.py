"""The ROS 1 message classes course solutions construct: ``std_msgs``, ``geometry_msgs``,
``sensor_msgs`` (the drop-in packages in :mod:`pickbus.course.compat` re-export them).

Each class is a plain Python data class with the ROS message's field names, field order (so
``Point(1, 2, 3)`` works as in ``rospy``) and defaults (numbers 0, strings "", lists empty,
nested messages default-constructed; ``Quaternion()`` is ``(0, 0, 0, 0)`` as in ROS). Times are
:class:`pickbus.course.rospy_api.Time`. Nothing is serialised: the course layer reads the fields
(e.g. ``tf.TransformBroadcaster.sendTransformMessage``, ``tf.TransformListener.transformPose``).
A class not provided raises :class:`~pickbus.course.UnsupportedCall` (a ``NotImplementedError``)
naming it: :func:`unsupported_message`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pickbus.course import UnsupportedCall
from pickbus.course.rospy_api import Duration as RosDuration, Time as RosTime

__all__ = ["STD_MSGS", "GEOMETRY_MSGS", "SENSOR_MSGS", "PACKAGES", "unsupported_message"]



# -- std_msgs ------------------------------------------------------------------------------------
@dataclass(slots=True)
class Header:
    seq: int = 0
    stamp: RosTime = field(default_factory=RosTime)
    frame_id: str = ""


@dataclass(slots=True)
class Bool:
    data: bool = False


@dataclass(slots=True)
class String:
    data: str = ""


@dataclass(slots=True)
class Float32:
    data: float = 0.0


@dataclass(slots=True)
class Float64:
    data: float = 0.0


@dataclass(slots=True)
class Int8:
    data: int = 0


@dataclass(slots=True)
class Int16:
    data: int = 0


@dataclass(slots=True)
class Int32:
    data: int = 0


@dataclass(slots=True)
class Int64:
    data: int = 0


@dataclass(slots=True)
class UInt8:
    data: int = 0


@dataclass(slots=True)
class UInt16:
    data: int = 0


@dataclass(slots=True)
class UInt32:
    data: int = 0


@dataclass(slots=True)
class UInt64:
    data: int = 0


@dataclass(slots=True)
class Empty:
    pass


@dataclass(slots=True)
class Time:
    data: RosTime = field(default_factory=RosTime)


@dataclass(slots=True)
class Duration:
    data: RosDuration = field(default_factory=RosDuration)


@dataclass(slots=True)
class ColorRGBA:
    r: float = 0.0
    g: float = 0.0
    b: float = 0.0
    a: float = 0.0


@dataclass(slots=True)
class MultiArrayDimension:
    label: str = ""
    size: int = 0
    stride: int = 0


@dataclass(slots=True)
class MultiArrayLayout:
    dim: list[MultiArrayDimension] = field(default_factory=list)
    data_offset: int = 0


@dataclass(slots=True)
class Float32MultiArray:
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: list[float] = field(default_factory=list)


@dataclass(slots=True)
class Float64MultiArray:
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: list[float] = field(default_factory=list)


@dataclass(slots=True)
class Int32MultiArray:
    layout: MultiArrayLayout = field(default_factory=MultiArrayLayout)
    data: list[int] = field(default_factory=list)


# -- geometry_msgs -------------------------------------------------------------------------------
@dataclass(slots=True)
class Point:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass(slots=True)
class Point32:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass(slots=True)
class Vector3:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass(slots=True)
class Quaternion:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0
    w: float = 0.0


@dataclass(slots=True)
class Pose:
    position: Point = field(default_factory=Point)
    orientation: Quaternion = field(default_factory=Quaternion)


@dataclass(slots=True)
class Pose2D:
    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0


@dataclass(slots=True)
class PoseStamped:
    header: Header = field(default_factory=Header)
    pose: Pose = field(default_factory=Pose)


@dataclass(slots=True)
class PoseArray:
    header: Header = field(default_factory=Header)
    poses: list[Pose] = field(default_factory=list)


@dataclass(slots=True)
class PoseWithCovariance:
    pose: Pose = field(default_factory=Pose)
    covariance: list[float] = field(default_factory=lambda: [0.0] * 36)


@dataclass(slots=True)
class PointStamped:
    header: Header = field(default_factory=Header)
    point: Point = field(default_factory=Point)


@dataclass(slots=True)
class Vector3Stamped:
    header: Header = field(default_factory=Header)
    vector: Vector3 = field(default_factory=Vector3)


@dataclass(slots=True)
class QuaternionStamped:
    header: Header = field(default_factory=Header)
    quaternion: Quaternion = field(default_factory=Quaternion)


@dataclass(slots=True)
class Transform:
    translation: Vector3 = field(default_factory=Vector3)
    rotation: Quaternion = field(default_factory=Quaternion)


@dataclass(slots=True)
class TransformStamped:
    header: Header = field(default_factory=Header)
    child_frame_id: str = ""
    transform: Transform = field(default_factory=Transform)


@dataclass(slots=True)
class Twist:
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass(slots=True)
class TwistStamped:
    header: Header = field(default_factory=Header)
    twist: Twist = field(default_factory=Twist)


@dataclass(slots=True)
class Accel:
    linear: Vector3 = field(default_factory=Vector3)
    angular: Vector3 = field(default_factory=Vector3)


@dataclass(slots=True)
class Wrench:
    force: Vector3 = field(default_factory=Vector3)
    torque: Vector3 = field(default_factory=Vector3)


@dataclass(slots=True)
class WrenchStamped:
    header: Header = field(default_factory=Header)
    wrench: Wrench = field(default_factory=Wrench)


# -- sensor_msgs ---------------------------------------------------------------------------------
@dataclass(slots=True)
class JointState:
    header: Header = field(default_factory=Header)
    name: list[str] = field(default_factory=list)
    position: list[float] = field(default_factory=list)
    velocity: list[float] = field(default_factory=list)
    effort: list[float] = field(default_factory=list)


@dataclass(slots=True)
class Image:
    header: Header = field(default_factory=Header)
    height: int = 0
    width: int = 0
    encoding: str = ""
    is_bigendian: int = 0
    step: int = 0
    data: bytes = b""


@dataclass(slots=True)
class CompressedImage:
    header: Header = field(default_factory=Header)
    format: str = ""
    data: bytes = b""


@dataclass(slots=True)
class RegionOfInterest:
    x_offset: int = 0
    y_offset: int = 0
    height: int = 0
    width: int = 0
    do_rectify: bool = False


@dataclass(slots=True)
class CameraInfo:
    header: Header = field(default_factory=Header)
    height: int = 0
    width: int = 0
    distortion_model: str = ""
    D: list[float] = field(default_factory=list)
    K: list[float] = field(default_factory=lambda: [0.0] * 9)
    R: list[float] = field(default_factory=lambda: [0.0] * 9)
    P: list[float] = field(default_factory=lambda: [0.0] * 12)
    binning_x: int = 0
    binning_y: int = 0
    roi: RegionOfInterest = field(default_factory=RegionOfInterest)


def _table(*classes: type) -> dict[str, type]:
    return {c.__name__: c for c in classes}


STD_MSGS = _table(Header, Bool, String, Float32, Float64, Int8, Int16, Int32, Int64, UInt8, UInt16, UInt32, UInt64,
                  Empty, Time, Duration, ColorRGBA, MultiArrayDimension, MultiArrayLayout, Float32MultiArray,
                  Float64MultiArray, Int32MultiArray)
GEOMETRY_MSGS = _table(Point, Point32, Vector3, Quaternion, Pose, Pose2D, PoseStamped, PoseArray, PoseWithCovariance,
                       PointStamped, Vector3Stamped, QuaternionStamped, Transform, TransformStamped, Twist,
                       TwistStamped, Accel, Wrench, WrenchStamped)
SENSOR_MSGS = _table(JointState, Image, CompressedImage, RegionOfInterest, CameraInfo)
#: package name -> its message classes by name
PACKAGES: dict[str, dict[str, type]] = {"std_msgs": STD_MSGS, "geometry_msgs": GEOMETRY_MSGS,
                                        "sensor_msgs": SENSOR_MSGS}

for _pkg, _classes in PACKAGES.items():
    for _cls in _classes.values():
        _cls._type = f"{_pkg}/{_cls.__name__}"  # type: ignore[attr-defined]  # rospy's message type name


def unsupported_message(package: str, name: str) -> Any:
    """What ``<package>.msg.<name>`` gives when the layer lacks the class: an error naming it."""
    if name.startswith("__"):
        raise AttributeError(name)
    raise UnsupportedCall(f"{package}.msg.{name} is not provided by the pickbus course layer (it provides "
                          f"{', '.join(sorted(PACKAGES[package]))})")

