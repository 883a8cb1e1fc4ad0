"""``roslib``: ``load_manifest`` does nothing (the course layer's modules are on the path already);
any other name raises ``NotImplementedError`` naming the call."""

from typing import Any

from pickbus.course import UnsupportedCall

__all__ = ["load_manifest"]


def load_manifest(package_name: str, *args: Any, **kwargs: Any) -> None:
    """ROS 1's manifest loading: nothing to load on pickbus."""


def __getattr__(name: str) -> Any:
    if name.startswith("__"):
        raise AttributeError(name)
    raise UnsupportedCall(f"roslib.{name} is not provided by the pickbus course layer (it provides load_manifest)")
