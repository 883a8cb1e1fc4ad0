"""The camera service's settings (``pickbus camera --help``; ``pickbus config camera`` shows the effective ones)."""

from __future__ import annotations

import dataclasses

from pickbus.image_codec import ENCODINGS
from pickbus.settings import ServiceSettings, arm_setting, setting, world_setting

__all__ = ["CameraSettings"]


@dataclasses.dataclass(frozen=True)
class CameraSettings(ServiceSettings):
    """source: a device index, a video file or a stream URL. calibration: the calibration file
    (intrinsics, distortion, T_ee_camera). fps: Hz (0: the source's own); latency_ms: exposure to
    grab, ms. The instance name defaults to ``camera-<arm>``."""

    source: str | None = setting(None, "a device index (0), a video file or a stream URL (rtsp://, http://)",
                                 env="PICKBUS_CAMERA_SOURCE")
    calibration: str | None = setting(None, "calibration YAML/JSON: width, height, camera_matrix, dist_coeffs, "
                                      "T_ee_camera (or an OpenCV FileStorage file)", env="PICKBUS_CAMERA_CALIBRATION")
    arm: str = arm_setting("whose eye-in-hand camera this is")
    fps: float = setting(0.0, "a file's pacing on the bus clock, or the rate asked of a device, Hz (0 = the "
                         "source's own)", low=0.0)
    latency_ms: float = setting(0.0, "exposure to grab latency, subtracted from the stamp (ms)", low=0.0)
    encoding: str = setting("rgb8", "wire encoding of the images", choices=sorted(ENCODINGS))
    jpeg_quality: int = setting(90, "JPEG quality of --encoding jpeg", low=1, high=100)
    loop: bool = setting(False, "a file: start again at its end (else exit 0)")
    world: str | None = setting(None, "world config YAML: the nominal T_ee_camera when the calibration has none",
                                env="PICKBUS_WORLD")
