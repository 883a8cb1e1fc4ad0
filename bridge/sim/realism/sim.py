"""One sim cell's realism at a level: the camera effects and robot noise of each arm, the world's variation.

:class:`SimRealism` is what the sim loop holds (``pickbus sim --realism``): built once after the
cell (block friction and mass varied, the harsh light set), stepped every physics step (turntable
drift), asked for each arm's :class:`~.camera.CameraEffects` and :class:`~.robot.RobotNoise`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from bridge.sim.physics import SimCell
from bridge.sim.realism import factor, rng_for, scaled
from bridge.sim.realism.camera import CameraEffects, camera_image_motion
from bridge.sim.realism.robot import RobotNoise
from bridge.sim.realism.world import TurntableDrift, harsh_light, vary_blocks
from pickbus.world.config import WorldConfig

__all__ = ["SimRealism"]


class SimRealism:
    """The effects of ``level`` ("off" | "typical" | "harsh") on ``cell``, seeded by ``seed``."""

    def __init__(self, cell: SimCell, world: WorldConfig, seed: int, level: str, teams: tuple[str, ...]) -> None:
        self.level = level
        self.cell = cell
        self.cfg = scaled(world.realism, level)
        self.on = factor(world.realism, level) > 0
        self.cameras: dict[str, CameraEffects] = {}
        self.robots: dict[str, RobotNoise] = {}
        self.blocks: dict[str, list[float]] = {}
        self.drift: TurntableDrift | None = None
        if not self.on:
            return
        for t in teams:
            self.robots[t] = RobotNoise(self.cfg.robot, rng_for(seed, "robot", t))
            if cell.arm(t).index.camera >= 0:
                self.cameras[t] = CameraEffects(self.cfg.camera, cell.camera_intrinsics(t), rng_for(seed, "camera", t))
        self.blocks = vary_blocks(cell, self.cfg.world, rng_for(seed, "blocks"))
        self.drift = TurntableDrift(cell, self.cfg.world, rng_for(seed, "turntable"))
        if level == "harsh":
            harsh_light(cell, world.realism.harsh_light_dir, world.realism.harsh_light_diffuse)

    def camera(self, team: str) -> CameraEffects | None:
        """``team``'s camera effects, None with realism off."""
        return self.cameras.get(team)

    def robot(self, team: str) -> RobotNoise | None:
        """``team``'s reading noise, None with realism off."""
        return self.robots.get(team)

    def step(self) -> None:
        """Per physics step: the turntable's drifting speed."""
        if self.drift is not None:
            self.drift.step()

    def expose(self, team: str, rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
        """The frame ``team``'s camera gives now for the rendered image ``rgb`` (as rendered when off)."""
        cam = self.cameras.get(team)
        if cam is None:
            return rgb
        c = self.cell
        motion = camera_image_motion(c.model, c.data, c.arm(team).index.camera, cam.fx, cam.fy,
                                     self.cfg.camera.blur_depth_m)
        return cam.apply(rgb, c.time, motion)

    def summary(self) -> dict[str, Any]:
        """What was applied, for the sim's log (never published)."""
        out: dict[str, Any] = {"level": self.level}
        if self.on:
            out.update(blocks=self.blocks, tau_bias={t: [round(float(b), 3) for b in r.tau_bias]
                                                     for t, r in self.robots.items()},
                       jpeg_quality=self.cfg.camera.jpeg_quality, latency_s=list(self.cfg.camera.latency_s))
        return out
