"""Which blocks stand on a goal platform (directly or on other such blocks), and their points.

Pure functions of poses, so tests can score a match from truth independently of the service.
A block rests on the platform when its lowest point is within ``tol`` of the platform top and its
centre is over the top; it rests on a stacked block when its lowest point is within ``tol`` of that
block's highest point and their centres are less than one edge apart horizontally.

At the final time only released blocks count (:func:`released_only`): a stacked block that touches
any part of a robot (MuJoCo contacts, ``BlockTruth.touching``) is excluded, with the reason.
"""

from __future__ import annotations

from typing import Mapping, NamedTuple, Sequence

import numpy as np

from pickbus.geometry import FloatArray as Arr

__all__ = ["BlockPose", "Excluded", "StackedBlock", "released_only", "score_stack"]


class BlockPose(NamedTuple):
    block_id: str
    value: int            # points per mm of altitude (10 static, 20 dynamic)
    T_world_block: Arr    # (4, 4)


class StackedBlock(NamedTuple):
    block_id: str
    value: int
    altitude_mm: float
    points: float


class Excluded(NamedTuple):
    """A block on the stack that does not count: id, why, altitude (mm above the goal top)."""

    block_id: str
    reason: str
    altitude_mm: float


def released_only(stack: Sequence[StackedBlock], touching: Mapping[str, Sequence[str]]
                  ) -> tuple[list[StackedBlock], list[Excluded]]:
    """Split a scored stack into the blocks that count and those still touching a robot.

    ``touching``: block id -> robot bodies in contact with it (``"blue/left_finger"``), as the sim's
    truth gives at the final time. A block held between the fingers (or pressed by any link) is
    excluded; the blocks under it still count (they rest on the stack on their own)."""
    counted: list[StackedBlock] = []
    excluded: list[Excluded] = []
    for s in stack:
        bodies = [b for b in touching.get(s.block_id, ()) if b]
        if bodies:
            excluded.append(Excluded(s.block_id, f"touching {', '.join(sorted(bodies))} at the final time",
                                     s.altitude_mm))
        else:
            counted.append(s)
    return counted, excluded


def _half_height(T: Arr, edge: float) -> float:
    """Half the vertical extent of a cube of ``edge`` with rotation T[:3, :3] (m)."""
    return 0.5 * edge * float(np.sum(np.abs(T[2, :3])))


def score_stack(blocks: Sequence[BlockPose], goal_centre: Arr, goal_size: tuple[float, float], edge: float,
                tol: float = 0.008) -> list[StackedBlock]:
    """Blocks standing on the goal platform whose top-surface centre is ``goal_centre`` (world, m)."""
    top = float(goal_centre[2])
    hx, hy = goal_size[0] / 2, goal_size[1] / 2
    info = []
    for b in blocks:
        c = b.T_world_block[:3, 3]
        h = _half_height(b.T_world_block, edge)
        info.append((b, c, c[2] - h, c[2] + h))
    stacked: dict[str, tuple[BlockPose, Arr, float, float]] = {}
    for b, c, lo, hi in info:
        if abs(lo - top) <= tol and abs(c[0] - goal_centre[0]) <= hx and abs(c[1] - goal_centre[1]) <= hy:
            stacked[b.block_id] = (b, c, lo, hi)
    grew = True
    while grew:
        grew = False
        for b, c, lo, hi in info:
            if b.block_id in stacked:
                continue
            for _, c2, _, hi2 in list(stacked.values()):
                if abs(lo - hi2) <= tol and float(np.hypot(c[0] - c2[0], c[1] - c2[1])) < edge:
                    stacked[b.block_id] = (b, c, lo, hi)
                    grew = True
                    break
    out = []
    for b, c, _, _ in stacked.values():
        alt = (float(c[2]) - top) * 1000.0
        out.append(StackedBlock(b.block_id, b.value, alt, b.value * alt))
    return sorted(out, key=lambda s: s.altitude_mm)
