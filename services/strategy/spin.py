"""The turntable's angular velocity from the strategy's own looks, to check the tracker's against.

Perception's tracker fits omega over a 60 s window of everything its camera saw, including what it
saw before this strategy started. After a swap from the periodic policy that window holds the
predecessor's capture-pose frames, where a block stopped by the fingers (or held by them at disk
height during the close-and-hold) sits still on the sliding disk: to the tracker a disk block that
does not turn. Five seconds of such frames pull the fitted omega to a tenth of the disk's, with a
small standard deviation (the tracker's warm start keeps it there for the next looks), and a
resumed strategy that took it planned every interception on a disk turning ten times too slowly.

:class:`OwnSpin` keeps the corrected sightings of the strategy's own arc looks (block, bus time,
angle about the disk centre). Each *stretch* (one block, consecutive sightings less than
``gap_s`` apart: one look) is a straight line in time whose slope is omega; the pooled slope
over the stretches of the last ``window_s`` is the estimate, with its standard error from the
residuals. One look at two or three blocks measures omega to a few per cent, as a fresh
strategy's tracker does from the same look. :func:`agree` says whether two estimates are the
same speed within their errors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["OwnSpin", "Spin", "agree", "pooled_slope"]


@dataclass(frozen=True)
class Spin:
    """An angular velocity (rad/s, CCW +), its 1-sigma, and how many sightings and stretches gave it."""

    omega: float
    std: float
    n: int
    stretches: int


def pooled_slope(stretches: list[tuple[np.ndarray, np.ndarray]]) -> Spin | None:
    """Common slope of the (times s, unwrapped angles rad) stretches, each with its own intercept
    (least squares); None when fewer than 3 sightings or no time spread."""
    sxy = sxx = 0.0
    n = 0
    used: list[tuple[np.ndarray, np.ndarray]] = []
    for t, a in stretches:
        if t.size < 2:
            continue
        dt, da = t - t.mean(), a - a.mean()
        sxy += float(dt @ da)
        sxx += float(dt @ dt)
        n += t.size
        used.append((dt, da))
    if n < 3 or sxx <= 1e-9:
        return None
    w = sxy / sxx
    dof = n - len(used) - 1
    ss = sum(float(np.sum((da - w * dt) ** 2)) for dt, da in used)
    std = math.sqrt(ss / dof / sxx) if dof > 0 else math.inf
    return Spin(w, std, n, len(used))


def agree(a: Spin, omega: float, std: float, k: float = 3.0, floor: float = 0.002) -> bool:
    """Whether ``omega`` +- ``std`` is the speed ``a`` measured: within ``k`` combined sigmas plus
    ``floor`` rad/s (the sigmas of a short look understate a few tenths of a mrad/s of bias)."""
    sa = a.std if math.isfinite(a.std) else 0.0
    sb = std if math.isfinite(std) else 0.0
    return abs(a.omega - omega) <= k * math.hypot(sa, sb) + floor


@dataclass
class OwnSpin:
    """The strategy's own sightings of disk blocks and the omega they give (see the module doc)."""

    window_s: float = 30.0
    gap_s: float = 1.0
    samples: dict[str, list[tuple[float, float]]] = field(default_factory=dict)

    def add(self, name: str, t_s: float, angle: float) -> None:
        """One sighting of ``name`` at bus time ``t_s``, at ``angle`` (rad) about the disk centre."""
        self.samples.setdefault(name, []).append((float(t_s), float(angle)))

    def _stretches(self, now_s: float) -> list[tuple[np.ndarray, np.ndarray]]:
        out = []
        for name, ss in self.samples.items():
            ss[:] = sorted(s for s in ss if now_s - s[0] <= self.window_s)
            run: list[tuple[float, float]] = []
            for s in ss + [(math.inf, 0.0)]:
                if run and s[0] - run[-1][0] > self.gap_s:
                    t = np.array([r[0] for r in run])
                    out.append((t, np.unwrap(np.array([r[1] for r in run]))))
                    run = []
                run.append(s)
        return out

    def estimate(self, now_s: float) -> Spin | None:
        """Pooled omega of the stretches seen in the last ``window_s`` before ``now_s``; None if too few."""
        return pooled_slope(self._stretches(now_s))
