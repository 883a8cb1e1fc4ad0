"""What a real webcam's driver delivers, applied to the sim's rendered eye-in-hand frames.

Per frame, in the order light takes: lens distortion (the published calibration's plumb_bob
coefficients, so perception must undistort), motion blur from the camera's own motion during the
exposure (the image motion at the image centre for a scene at ``blur_depth_m``, one linear kernel
per frame: rotation about the optical axis is not blurred), the exposure / light level of the moment
(two slow seeded waves), shot noise (variance proportional to the signal) and read noise, 8-bit
quantisation, then JPEG at the configured quality. Delivery: each frame arrives ``latency`` after its
exposure (uniform in ``latency_s``; frames stay in order, as a driver's queue keeps them), some
never (``drop_probability``). The image stamp is the exposure time. Magnitudes: docs/reference/sim.md, "Realism levels".
"""

from __future__ import annotations

import math

import cv2
import mujoco
import numpy as np
import numpy.typing as npt

from pickbus.world.sections import CameraRealismConfig
from pickbus.image_codec import jpeg_bytes

__all__ = ["CameraEffects", "camera_image_motion"]

U8 = npt.NDArray[np.uint8]


def camera_image_motion(model: mujoco.MjModel, data: mujoco.MjData, cam: int, fx: float, fy: float,
                        depth_m: float) -> tuple[float, float]:
    """Image velocity (px/s, OpenCV u right, v down) at the image centre of camera ``cam`` from its
    own motion: a point on the optical axis at ``depth_m`` seen from a camera moving with linear
    velocity v and angular velocity w (camera frame) moves by ``du = fx (-vx / Z - wy)``,
    ``dv = fy (-vy / Z + wx)``."""
    vel = np.zeros(6)
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_CAMERA, cam, vel, 1)  # [rot, lin], camera frame
    w_mj, v_mj = vel[:3], vel[3:]
    # MuJoCo camera: x right, y up, z backward -> OpenCV: x right, y down, z forward
    wx, wy = float(w_mj[0]), -float(w_mj[1])
    vx, vy = float(v_mj[0]), -float(v_mj[1])
    return fx * (-vx / depth_m - wy), fy * (-vy / depth_m + wx)


def _line_kernel(dx: float, dy: float) -> npt.NDArray[np.float32] | None:
    """Normalised linear motion-blur kernel along (dx, dy) px; None when shorter than 1 px."""
    length = math.hypot(dx, dy)
    if length < 1.0:
        return None
    n = int(math.ceil(length)) | 1
    k = np.zeros((n, n), np.float32)
    c = n // 2
    steps = max(2, int(math.ceil(length * 2)))
    for i in range(steps + 1):
        s = i / steps - 0.5
        x, y = c + s * dx, c + s * dy
        x0, y0 = int(math.floor(x)), int(math.floor(y))
        fx_, fy_ = x - x0, y - y0
        for xx, yy, wgt in ((x0, y0, (1 - fx_) * (1 - fy_)), (x0 + 1, y0, fx_ * (1 - fy_)),
                            (x0, y0 + 1, (1 - fx_) * fy_), (x0 + 1, y0 + 1, fx_ * fy_)):
            if 0 <= xx < n and 0 <= yy < n:
                k[yy, xx] += wgt
    return k / float(k.sum())


class CameraEffects:
    """One camera's effects at one level (``cfg`` already scaled, see :func:`..scaled`).

    intrinsics: (fx, fy, cx, cy, width, height) of the rendered pinhole image (px).
    """

    def __init__(self, cfg: CameraRealismConfig, intrinsics: tuple[float, float, float, float, int, int],
                 rng: np.random.Generator) -> None:
        self.cfg = cfg
        self.rng = rng
        fx, fy, cx, cy, w, h = intrinsics
        self.fx, self.fy = float(fx), float(fy)
        self.size = (int(w), int(h))
        self.distortion: tuple[float, ...] = tuple(float(d) for d in cfg.distortion) \
            if any(d != 0 for d in cfg.distortion) else ()
        self._maps: tuple[npt.NDArray[np.int16], npt.NDArray[np.uint16]] | None = None
        if self.distortion:
            K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
            u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
            pts = np.stack([u.ravel(), v.ravel()], axis=1).reshape(-1, 1, 2)
            # for each output (distorted) pixel, where the ideal pinhole image has it
            und = cv2.undistortPoints(pts, K, np.asarray(self.distortion), P=K).reshape(h, w, 2)
            m1, m2 = cv2.convertMaps(und[..., 0].astype(np.float32), und[..., 1].astype(np.float32), cv2.CV_16SC2)
            self._maps = (np.asarray(m1, np.int16), np.asarray(m2, np.uint16))  # fixed point: faster remap
        self._phase = rng.uniform(0.0, 2 * math.pi, 2)
        #: unit normal samples, drawn once: each frame takes a slice at a random offset (a frame's
        #: noise is white and independent of the last one's for all practical purposes, ~50x cheaper)
        n = int(w) * int(h) * 3
        self._pool = rng.standard_normal(2 * n, dtype=np.float32)
        #: noise std (DN) by 8-bit level: read noise and shot noise
        lv = np.arange(256, dtype=np.float64)
        self._sigma_lut = np.sqrt(cfg.read_noise_dn ** 2 + cfg.shot_gain_dn * lv).astype(np.float32)
        self._last_delivery_s = -math.inf

    @property
    def active(self) -> bool:
        """Whether any effect is on (``off`` leaves the frames as rendered)."""
        c = self.cfg
        return bool(self.distortion or c.read_noise_dn > 0 or c.shot_gain_dn > 0 or c.exposure_s > 0
                    or c.light_amplitude > 0 or c.latency_s[1] > 0 or c.drop_probability > 0 or c.jpeg_quality < 100)

    def light_gain(self, t_s: float) -> float:
        """Exposure / light level factor at sim time ``t_s`` (1 = as rendered)."""
        a, (p1, p2) = self.cfg.light_amplitude, self.cfg.light_period_s
        return 1.0 + a * (0.6 * math.sin(2 * math.pi * t_s / p1 + self._phase[0])
                          + 0.4 * math.sin(2 * math.pi * t_s / p2 + self._phase[1]))

    def apply(self, rgb: U8, t_s: float, image_velocity_px_s: tuple[float, float] = (0.0, 0.0)) -> U8:
        """The frame the sensor gives for the rendered pinhole image ``rgb`` exposed at ``t_s``."""
        c = self.cfg
        img = rgb
        if self._maps is not None:
            img = np.asarray(cv2.remap(img, self._maps[0], self._maps[1], cv2.INTER_LINEAR,
                                       borderMode=cv2.BORDER_REPLICATE), np.uint8)
        k = _line_kernel(image_velocity_px_s[0] * c.exposure_s, image_velocity_px_s[1] * c.exposure_s)
        if k is not None:
            img = np.asarray(cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REPLICATE), np.uint8)
        gain = self.light_gain(t_s)
        if gain != 1.0:  # exposure: a lookup table per frame (saturating at 255)
            lut = np.clip(np.arange(256, dtype=np.float64) * gain + 0.5, 0, 255).astype(np.uint8)
            img = np.asarray(cv2.LUT(img, lut), np.uint8)
        if c.read_noise_dn <= 0 and c.shot_gain_dn <= 0:
            return np.ascontiguousarray(img)
        n = img.size
        start = int(self.rng.integers(0, self._pool.size - n))
        noise = self._pool[start:start + n].reshape(img.shape)
        f = self._sigma_lut[img] * noise
        f += img
        out: U8 = np.clip(f + 0.5, 0, 255).astype(np.uint8)
        return out

    def encode(self, rgb: U8) -> bytes:
        """JPEG bytes of an RGB frame at the configured quality."""
        return jpeg_bytes(rgb, self.cfg.jpeg_quality)

    def delivery_time(self, exposure_s: float) -> float | None:
        """When a frame exposed at ``exposure_s`` arrives (sim s), or None if it is dropped. Frames
        arrive in exposure order (a later frame never overtakes an earlier one)."""
        c = self.cfg
        if c.drop_probability > 0 and self.rng.random() < c.drop_probability:
            return None
        lo, hi = c.latency_s
        t = exposure_s + (float(self.rng.uniform(lo, hi)) if hi > 0 else 0.0)
        t = max(t, self._last_delivery_s)
        self._last_delivery_s = t
        return t
