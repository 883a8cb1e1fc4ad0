"""Physical variation of the sim world: each block's friction and mass, the turntable's speed drift.

:func:`vary_blocks` scales each block's sliding friction and mass (inertia with it: same density)
by ``1 + u``, u uniform in +- the configured fraction, once at the start. :class:`TurntableDrift`
sets the turntable's velocity actuator to the layout speed x ``1 + d(t)``, d the sum of two slow
seeded waves bounded by the configured fraction. Magnitudes: docs/reference/sim.md, "Realism levels".
"""

from __future__ import annotations

import math

import numpy as np

from bridge.sim.physics import SimCell
from pickbus.world.sections import WorldRealismConfig

__all__ = ["TurntableDrift", "vary_blocks", "harsh_light"]


def vary_blocks(cell: SimCell, cfg: WorldRealismConfig, rng: np.random.Generator) -> dict[str, list[float]]:
    """Scale every block's friction and mass; returns the factors (block id order) for the log."""
    m, ix = cell.model, cell.index
    n = len(ix.block_geom)
    f_fric = 1.0 + rng.uniform(-1.0, 1.0, n) * cfg.block_friction_frac
    f_mass = 1.0 + rng.uniform(-1.0, 1.0, n) * cfg.block_mass_frac
    for i in range(n):
        g, b = int(ix.block_geom[i]), int(ix.block_body[i])
        m.geom_friction[g, 0] *= f_fric[i]
        m.body_mass[b] *= f_mass[i]
        m.body_inertia[b] *= f_mass[i]
    cell.forward()
    return {"friction": [round(float(v), 3) for v in f_fric], "mass": [round(float(v), 3) for v in f_mass]}


def harsh_light(cell: SimCell, direction: tuple[float, float, float], diffuse: float) -> None:
    """Light the scene from ``direction`` (the way the light travels, world) with ``diffuse`` (0..1)."""
    m = cell.model
    if m.nlight == 0:
        return
    d = np.asarray(direction, float)
    m.light_dir[0] = d / np.linalg.norm(d)
    m.light_diffuse[0] = [diffuse] * 3


class TurntableDrift:
    """The turntable's speed over the match: nominal x (1 + d(t)), |d| <= ``turntable_drift_frac``."""

    def __init__(self, cell: SimCell, cfg: WorldRealismConfig, rng: np.random.Generator) -> None:
        self.cell = cell
        self.cfg = cfg
        self.omega0 = float(cell.layout.turntable_speed)
        self.phase = rng.uniform(0.0, 2 * math.pi, 2)

    def factor(self, t_s: float) -> float:
        """Speed factor at sim time ``t_s``."""
        a, (p1, p2) = self.cfg.turntable_drift_frac, self.cfg.turntable_drift_period_s
        return 1.0 + a * (0.7 * math.sin(2 * math.pi * t_s / p1 + self.phase[0])
                          + 0.3 * math.sin(2 * math.pi * t_s / p2 + self.phase[1]))

    def step(self) -> None:
        """Set the turntable's speed reference for the current sim time."""
        if self.cfg.turntable_drift_frac > 0:
            self.cell.data.ctrl[self.cell.index.turntable_actuator] = self.omega0 * self.factor(self.cell.time)
