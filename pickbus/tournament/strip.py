"""A strip of overview frames for a tournament match's report.

Input: the sim's fixed overview camera (``sim/overview``, :class:`pickbus.v1.camera_pb2.CameraImage`,
RGB8), which the match asks for at :func:`overview_rate` (``frames`` intervals over the match, so a
frame at 0 s, one every ``duration / frames`` s and one at the end). Output: :attr:`OverviewStrip.frames`,
``[match s, JPEG as base64]`` each ``width`` pixels wide, which the result JSON keeps and the page
shows inline (``data:`` URIs: the page needs no other file).
"""

from __future__ import annotations

import base64
import threading

import cv2
import numpy as np

from pickbus.v1 import camera_pb2

__all__ = ["OverviewStrip", "overview_rate", "FRAMES", "WIDTH"]

FRAMES = 8      # intervals of the match: FRAMES + 1 frames
WIDTH = 240     # px of a thumbnail
QUALITY = 70    # JPEG quality


def overview_rate(duration_s: float, frames: int = FRAMES) -> float:
    """The overview camera's rate (Hz of sim time) for ``frames`` intervals over ``duration_s``."""
    return frames / duration_s if duration_s > 0 else 0.0


class OverviewStrip:
    """Keeps a thumbnail of each overview frame up to ``duration_s`` (callbacks may come on any thread)."""

    def __init__(self, duration_s: float, width: int = WIDTH, quality: int = QUALITY) -> None:
        self.duration_s, self.width, self.quality = duration_s, width, quality
        self.frames: list[list[float | str]] = []
        self.errors = 0
        self._lock = threading.Lock()

    def on_frame(self, m: camera_pb2.CameraImage) -> None:
        t = m.header.stamp_ns * 1e-9
        if t > self.duration_s + 0.5 or m.encoding != camera_pb2.CameraImage.RGB8 \
                or len(m.data) != m.width * m.height * 3 or m.width == 0:
            self.errors += t <= self.duration_s + 0.5
            return
        rgb = np.frombuffer(m.data, np.uint8).reshape(m.height, m.width, 3)
        h = max(1, round(m.height * self.width / m.width))
        small = cv2.resize(rgb, (self.width, h), interpolation=cv2.INTER_AREA)
        ok, jpg = cv2.imencode(".jpg", cv2.cvtColor(small, cv2.COLOR_RGB2BGR),
                               [cv2.IMWRITE_JPEG_QUALITY, self.quality])
        if not ok:
            self.errors += 1
            return
        with self._lock:
            self.frames.append([round(t, 2), base64.b64encode(jpg.tobytes()).decode("ascii")])

    def sorted_frames(self) -> list[list[float | str]]:
        with self._lock:
            return sorted(self.frames, key=lambda f: float(f[0]))
