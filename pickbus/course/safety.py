"""The course's table check (``core.safety.Safety``): no commanded configuration may put the hand
or joints 4-7 below the table margin.

Heights are z in the arm's base frame (``panda_link0``; the table top is z = 0), m, from the
pickbus Panda model's FK: link 4..7 origins, the flange and the hand's tool centre point.
"""

from __future__ import annotations



import numpy as np
from numpy.typing import ArrayLike

from pickbus.kin.fk import FLANGE, FRAME_NAMES, TCP, fk_frames

__all__ = ["TABLE_MARGIN_M", "Safety", "lowest_point"]

#: the lowest z (m, base frame) a checked frame may have
TABLE_MARGIN_M = 0.05
#: indices of fk_frames checked: link4 .. link7, the flange, the TCP
_CHECKED = (3, 4, 5, 6, FLANGE, TCP)


def lowest_point(q: ArrayLike) -> tuple[str, float]:
    """The checked frame lowest at ``q`` and its z (m, base frame)."""
    frames = fk_frames(np.asarray(q, dtype=float))
    zs = [(FRAME_NAMES[i], float(frames[i][2, 3])) for i in _CHECKED]
    return min(zs, key=lambda nz: nz[1])


class Safety:
    """``test_new_configuration(q)``: True when every checked frame is at or above the margin."""

    def __init__(self, margin_m: float = TABLE_MARGIN_M) -> None:
        self.margin_m = margin_m

    def test_new_configuration(self, q: ArrayLike) -> bool:
        try:
            _, z = lowest_point(q)
        except ValueError:  # not 7 joints
            return False
        return bool(np.isfinite(z) and z >= self.margin_m)
