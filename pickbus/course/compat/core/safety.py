"""``core.safety``: the course's ``Safety`` table check (see :mod:`pickbus.course.safety`)."""

from pickbus.course.safety import Safety

__all__ = ["Safety"]
