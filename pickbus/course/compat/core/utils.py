"""``core.utils``: ``time_in_seconds`` and the transform helpers (see :mod:`pickbus.course.utils`)."""

from pickbus.course.utils import pitch, roll, time_in_seconds, trans, transform, yaw

__all__ = ["time_in_seconds", "trans", "roll", "pitch", "yaw", "transform"]
