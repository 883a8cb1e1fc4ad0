"""``core.utils``: the course's transform helpers (its exact conventions) and its clock.

``trans(d)`` is a translation by ``d`` (m); ``roll(a)``, ``pitch(a)``, ``yaw(a)`` rotate by ``a``
(rad) about x, y, z; ``transform(d, rpy) = trans(d) @ roll(r) @ pitch(p) @ yaw(y)``. The course's
``pitch(a)`` is ``[[c, 0, -s], [0, 1, 0], [s, 0, c]]`` (a rotation by -a about y), kept as it is so
solutions that built on it compute what they computed in the course.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from pickbus.geometry import FloatArray

__all__ = ["time_in_seconds", "trans", "roll", "pitch", "yaw", "transform"]


def time_in_seconds() -> float:
    """Bus time in seconds (sim time in a match; 0 until it starts), as the course's ROS time under
    ``use_sim_time``."""
    from pickbus.course import clock
    from pickbus.course.session import session

    session()
    return clock.script_now_s()


def trans(d: Sequence[float]) -> FloatArray:
    """4x4 homogeneous translation by ``d`` (3,), m."""
    T = np.eye(4)
    T[:3, 3] = np.asarray(d, dtype=float)[:3]
    return T


def roll(a: float) -> FloatArray:
    """4x4 rotation by ``a`` rad about x."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def pitch(a: float) -> FloatArray:
    """4x4 of the course's ``pitch(a)``: ``[[c, 0, -s], [0, 1, 0], [s, 0, c]]``."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, -s, 0], [0, 1.0, 0, 0], [s, 0, c, 0], [0, 0, 0, 1]])


def yaw(a: float) -> FloatArray:
    """4x4 rotation by ``a`` rad about z."""
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])


def transform(d: Sequence[float], rpy: Sequence[float]) -> FloatArray:
    """``trans(d) @ roll(rpy[0]) @ pitch(rpy[1]) @ yaw(rpy[2])``."""
    return trans(d) @ roll(rpy[0]) @ pitch(rpy[1]) @ yaw(rpy[2])
