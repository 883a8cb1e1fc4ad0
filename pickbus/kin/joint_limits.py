"""Joint goals kept inside the position limits, for clients that clamp what they send (the course
layer's arm, :mod:`pickbus.course.arm`): the margin and the clamp. The bridge's own checks, which
refuse what is outside, are :mod:`bridge.limits`.

Positions in rad, one value per joint, in joint order.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from pickbus.geometry import FloatArray as Vec

__all__ = ["CLAMP_MARGIN_RAD", "clamp_positions"]

#: how far inside the position limits a client keeps a goal it clamps, rad. A goal at the limit
#: itself is accepted, but the arm that arrives there reads beyond it (the encoders' noise, the
#: servo's overshoot: 1e-4 rad and more against the 1e-6 tolerance), so the next trajectory, which
#: starts from that reading, would be refused POSITION_LIMIT. 5 mrad (0.3 deg) is far beyond both.
CLAMP_MARGIN_RAD = 0.005


def clamp_positions(lower: Vec, upper: Vec, q: npt.ArrayLike, margin_rad: float = CLAMP_MARGIN_RAD) -> Vec:
    """``q`` (rad) clamped into ``[lower + margin_rad, upper - margin_rad]`` (each joint's range
    shrunk by the margin, at most to its middle): a position :func:`bridge.limits.check_positions` accepts, and
    one the arm can reach and leave again (see :data:`CLAMP_MARGIN_RAD`). ``margin_rad=0`` clamps to
    the limits themselves. Raises ValueError when the sizes differ or a value is not finite."""
    lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    arr = np.asarray(q, dtype=float).reshape(-1)
    if arr.shape != lo.shape or lo.shape != hi.shape:
        raise ValueError(f"clamp_positions: {arr.size} values for {lo.size} joints")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"clamp_positions: values not finite: {arr.tolist()!r}")
    m = np.minimum(max(0.0, float(margin_rad)), (hi - lo) / 2)
    return np.asarray(np.clip(arr, lo + m, hi - m))
