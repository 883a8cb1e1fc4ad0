"""What a real Panda's state reading says: the sim's exact readings with measurement noise.

Joint positions and velocities get white noise; the external torques white noise plus a constant
per-joint bias (the model-based estimate's offset, drawn once per match); the gripper width white
noise. The sim's physics and the hand's own control still use the true values (the robot's
firmware has its own sensors); only what the bridge reports is affected. Magnitudes: docs/reference/sim.md, "Realism levels".
"""

from __future__ import annotations

import numpy as np

from bridge.interface import Observation
from pickbus.world.sections import RobotRealismConfig

__all__ = ["RobotNoise"]


class RobotNoise:
    """Noise of one arm's readings at one level (``cfg`` already scaled)."""

    def __init__(self, cfg: RobotRealismConfig, rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        self.tau_bias = rng.uniform(-1.0, 1.0, 7) * cfg.tau_ext_bias_nm  #: N m, constant for the match

    @property
    def active(self) -> bool:
        c = self.cfg
        return any(v > 0 for v in (c.q_noise_rad, c.dq_noise_rad_s, c.tau_ext_noise_nm, c.tau_ext_bias_nm,
                                   c.gripper_width_noise_m))

    def apply(self, obs: Observation) -> Observation:
        """``obs`` as the robot would report it."""
        if not self.active:
            return obs
        c, n = self.cfg, self.rng.standard_normal(22)
        return obs._replace(
            q=np.asarray(obs.q, float) + c.q_noise_rad * n[0:7],
            dq=np.asarray(obs.dq, float) + c.dq_noise_rad_s * n[7:14],
            tau_ext=np.asarray(obs.tau_ext, float) + self.tau_bias + c.tau_ext_noise_nm * n[14:21],
            gripper_width=float(obs.gripper_width) + c.gripper_width_noise_m * float(n[21]))
