"""Sim-to-real effects of the sim bridge, by level (``pickbus sim --realism off|typical|harsh``).

The magnitudes live in the world config (``realism:`` in ``challenge.yaml``,
:class:`pickbus.world.config.RealismConfig`); this package turns a level into effective parameters
and applies them where a real cell has them:

- :mod:`.camera`: what the camera driver delivers (noise, motion blur, light level, lens
  distortion, JPEG, latency with jitter, dropped frames);
- :mod:`.robot`: what the robot's state reading says (joint, torque and gripper noise, torque bias);
- :mod:`.world`: the physics (each block's friction and mass, the turntable's speed drift).

Everything is seeded from the world seed, and hidden from the services: only the sim knows the
level (the published calibration carries the lens distortion, as a calibrated real camera's would).
``off`` is exactly the sim without realism.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pickbus.errors import ConfigError
from pickbus.world.config import REALISM_LEVELS, RealismConfig

__all__ = ["REALISM_LEVELS", "factor", "rng_for", "scaled"]


def factor(cfg: RealismConfig, level: str) -> float:
    """How much of the ``typical`` camera and robot effects a level applies: 0, 1 or ``harsh_factor``."""
    if level not in REALISM_LEVELS:
        raise ConfigError(f"realism level {level!r}; valid: {', '.join(REALISM_LEVELS)}")
    return {"off": 0.0, "typical": 1.0, "harsh": cfg.harsh_factor}[level]


def scaled(cfg: RealismConfig, level: str) -> RealismConfig:
    """``cfg`` with the camera and robot magnitudes of ``level`` (world variation is the same for
    ``typical`` and ``harsh``; all zero for ``off``)."""
    k = factor(cfg, level)
    c, r, w = cfg.camera, cfg.robot, cfg.world
    cam = dataclasses.replace(
        c, read_noise_dn=k * c.read_noise_dn, shot_gain_dn=k * c.shot_gain_dn, exposure_s=k * c.exposure_s,
        light_amplitude=k * c.light_amplitude,
        distortion=tuple(k * d for d in c.distortion),  # type: ignore[arg-type]
        jpeg_quality=int(round(max(1.0, 100 - k * (100 - c.jpeg_quality)))) if k > 0 else 100,
        latency_s=(k * c.latency_s[0], k * c.latency_s[1]), drop_probability=min(0.5, k * c.drop_probability))
    rob = dataclasses.replace(
        r, q_noise_rad=k * r.q_noise_rad, dq_noise_rad_s=k * r.dq_noise_rad_s,
        tau_ext_noise_nm=k * r.tau_ext_noise_nm, tau_ext_bias_nm=k * r.tau_ext_bias_nm,
        gripper_width_noise_m=k * r.gripper_width_noise_m)
    on = 1.0 if k > 0 else 0.0
    wor = dataclasses.replace(w, block_friction_frac=on * w.block_friction_frac,
                              block_mass_frac=on * w.block_mass_frac, turntable_drift_frac=on * w.turntable_drift_frac)
    return dataclasses.replace(cfg, camera=cam, robot=rob, world=wor)


def rng_for(seed: int, *what: str) -> np.random.Generator:
    """An independent generator per (world seed, effect, ...), e.g. ``rng_for(3, "camera", "blue")``."""
    words = [int.from_bytes(w.encode()[:8].ljust(8, b"\0"), "little") for w in what]
    return np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EA1, *words]))
