"""ROS messages of :mod:`pickbus.course.ros_msgs` as JSON (a script's own topics travel as
``pickbus.v1.RosMessage``: its type and this JSON; :mod:`pickbus.course.topics`)."""

from __future__ import annotations

import base64
import dataclasses
import json
import typing
from typing import Any

import numpy as np

from pickbus.course.rospy_api import Duration, ROSException

__all__ = ["to_json", "from_json", "class_name"]


def class_name(data_class: Any) -> str:
    """A message class's ROS type (``std_msgs/Float64``), else its name."""
    t = getattr(data_class, "_type", None)
    return t if isinstance(t, str) else getattr(data_class, "__qualname__", repr(data_class))


def _plain(v: Any) -> Any:
    """A ROS message's value as JSON data (times ``{"secs", "nsecs"}``, bytes base64)."""
    if isinstance(v, Duration):   # rospy Time too
        return {"secs": int(v.secs), "nsecs": int(v.nsecs)}
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return {f.name: _plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (bytes, bytearray, memoryview)):
        return base64.b64encode(bytes(v)).decode("ascii")
    if isinstance(v, np.ndarray):
        return [_plain(x) for x in v.tolist()]
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise ROSException(f"cannot serialise a {type(v).__name__} ({v!r}) in a ROS message")


def to_json(msg: Any) -> str:
    """A message of :mod:`pickbus.course.ros_msgs` as one JSON object (ROS field names; numpy values
    as numbers and lists); ROSException for a value JSON cannot hold."""
    return json.dumps(_plain(msg), separators=(",", ":"))


_hints_cache: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    h = _hints_cache.get(cls)
    if h is None:
        h = _hints_cache[cls] = typing.get_type_hints(cls)
    return h


def _value(tp: Any, v: Any) -> Any:
    if typing.get_origin(tp) is list:
        args = typing.get_args(tp)
        if not isinstance(v, list):
            raise ValueError(f"expected a list, got {type(v).__name__}")
        return [_value(args[0] if args else Any, x) for x in v]
    if tp is bytes:
        return base64.b64decode(v, validate=True) if isinstance(v, str) else bytes(v)
    if isinstance(tp, type):
        if issubclass(tp, Duration):
            return tp(int(v["secs"]), int(v["nsecs"]))
        if dataclasses.is_dataclass(tp):
            return _from_plain(tp, v)
        if tp in (float, int, str, bool):
            return tp(v)
    return v


def _from_plain(cls: type, obj: Any) -> Any:
    if not isinstance(obj, dict):
        raise ValueError(f"a {class_name(cls)} is a JSON object, got {type(obj).__name__}")
    hints = _hints(cls)
    return cls(**{f.name: _value(hints[f.name], obj[f.name]) for f in dataclasses.fields(cls) if f.name in obj})


def from_json(data_class: type, text: str) -> Any:
    """The ``data_class`` message of :func:`to_json`'s text (fields it lacks keep their defaults);
    ValueError / KeyError / TypeError for text that is not one."""
    return _from_plain(data_class, json.loads(text))
