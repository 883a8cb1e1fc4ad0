"""``core.interfaces``: ``ArmController`` and ``ObjectDetector`` (see :mod:`pickbus.course.arm`,
:mod:`pickbus.course.detector`)."""

from pickbus.course.arm import ArmController
from pickbus.course.detector import ObjectDetector

__all__ = ["ArmController", "ObjectDetector"]
