"""The one name table between the pickbus world and the course.

World blocks: ``static_<team>_<i>`` (i = 0..3, on the team's static platform) and ``dynamic_<i>``
(i = 0..7, on the turntable). Course names: ``cube{N}_static`` with N = 1..4 (the team's own static
blocks) and ``cube{N}_dynamic`` with N = 5..12. The other team's static blocks have no course name
(the course world lists only a team's own ones): :func:`course_name` returns None for them.
"""

from __future__ import annotations

__all__ = ["STATIC_PER_TEAM", "DYNAMIC_COUNT", "table", "course_name", "world_name"]

STATIC_PER_TEAM = 4
DYNAMIC_COUNT = 8
_FIRST_DYNAMIC = STATIC_PER_TEAM + 1   # cube5_dynamic is dynamic_0


def table(team: str) -> dict[str, str]:
    """World name -> course name for ``team`` (every block that has a course name)."""
    out = {f"static_{team}_{i}": f"cube{i + 1}_static" for i in range(STATIC_PER_TEAM)}
    out.update({f"dynamic_{i}": f"cube{i + _FIRST_DYNAMIC}_dynamic" for i in range(DYNAMIC_COUNT)})
    return out


def course_name(world: str, team: str) -> str | None:
    """``static_blue_2`` -> ``cube3_static`` (for team blue), ``dynamic_0`` -> ``cube5_dynamic``;
    None for a block the course does not name (the other team's static blocks, unknown names)."""
    return table(team).get(world)


def world_name(course: str, team: str) -> str | None:
    """The inverse of :func:`course_name`."""
    return {c: w for w, c in table(team).items()}.get(course)
