"""Perception's settings (``pickbus perception --help``; ``pickbus config perception`` shows the effective ones)."""

from __future__ import annotations

import dataclasses

from pickbus.settings import ServiceSettings, arm_setting, setting, world_setting

__all__ = ["PerceptionSettings"]


@dataclasses.dataclass(frozen=True)
class PerceptionSettings(ServiceSettings):
    """arm: whose camera and joint state. calibration: a camera calibration file (None: the sim's
    nominal T_ee_camera and each image's intrinsics). Rates are Hz of bus time; state_wait is wall s.
    The instance name defaults to ``perception-<arm>``."""

    arm: str = arm_setting("whose camera and joint state")
    world: str | None = world_setting()
    calibration: str | None = setting(None, "camera calibration YAML (intrinsics and/or T_ee_camera); default: the "
                                      "sim's nominal T_ee_camera and the intrinsics carried by each image",
                                      env="PICKBUS_CAMERA_CALIBRATION")
    any_size: bool = setting(False, "accept image sizes other than the configured camera's")
    debug_rate: float = setting(5.0, "debug image rate, Hz bus time (0 = off)", low=0.0)
    track_rate: float = setting(10.0, "turntable track rate, Hz bus time (0 = off)", low=0.0)
    jpeg_quality: int = setting(80, "debug image JPEG quality", low=1, high=100)
    state_wait: float = setting(0.2, "wall seconds to wait for the joint state covering an image's stamp", low=0.0)
