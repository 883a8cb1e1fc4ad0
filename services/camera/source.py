"""Frames from OpenCV ``VideoCapture``: a device index (``0``), a video file or a stream URL.

:class:`VideoSource` opens the source, grabs frames and stamps each on the bus clock at the moment
``grab()`` returned (the exposure time, less the configured latency), then decodes it (``retrieve``)
to RGB. A file is paced at its own frame rate (or ``fps``) on the bus clock and may loop; a device or
URL delivers at its own rate. A source that fails to open or stops delivering raises
:class:`SourceError` (the service reports it and retries).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import numpy.typing as npt

from pickbus.errors import PickbusError

__all__ = ["VideoSource", "SourceError", "Grabbed", "source_kind"]


class SourceError(PickbusError):
    """The video source cannot be opened or stopped delivering frames."""


@dataclasses.dataclass(frozen=True)
class Grabbed:
    """One frame: ``rgb`` (H, W, 3) uint8, ``stamp_ns`` exposure time on the bus clock, ``index`` from 0."""

    rgb: npt.NDArray[np.uint8]
    stamp_ns: int
    index: int


def source_kind(source: str) -> str:
    """``device`` (an integer index), ``url`` (``scheme://...``) or ``file``."""
    if source.strip().isdigit():
        return "device"
    return "url" if "://" in source else "file"


class VideoSource:
    """One opened ``cv2.VideoCapture``.

    now_ns: the bus clock. fps: pacing of a file (0 = the file's own rate, 30 if it has none); for
    a device, a requested rate. latency_ns: subtracted from the grab time (exposure before readout).
    """

    def __init__(self, source: str, now_ns: Callable[[], int], *, fps: float = 0.0, latency_ns: int = 0,
                 width: int = 0, height: int = 0) -> None:
        self.source = source
        self.kind = source_kind(source)
        self.now_ns = now_ns
        self.latency_ns = latency_ns
        if self.kind == "file" and not Path(source).is_file():
            raise SourceError(f"video file {source!r} does not exist")
        self.cap = cv2.VideoCapture(int(source)) if self.kind == "device" else cv2.VideoCapture(source)
        if not self.cap.isOpened():
            raise SourceError(f"OpenCV cannot open {self.kind} {source!r}")
        if self.kind == "device":
            if width and height:
                self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
                self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
            if fps:
                self.cap.set(cv2.CAP_PROP_FPS, fps)
        own = float(self.cap.get(cv2.CAP_PROP_FPS) or 0.0)
        self.fps = fps or (own if 0 < own < 1000 else 30.0)
        self.index = 0

    @property
    def paced(self) -> bool:
        """Whether this source must be paced by the reader (a file delivers as fast as it is read)."""
        return self.kind == "file"

    def read(self) -> Grabbed | None:
        """The next frame, or None at the end of a file; raises :class:`SourceError` when a live source fails."""
        if not self.cap.grab():
            if self.kind == "file":
                return None
            raise SourceError(f"{self.kind} {self.source!r} stopped delivering frames")
        stamp = self.now_ns() - self.latency_ns
        ok, bgr = self.cap.retrieve()
        if not ok or bgr is None:
            raise SourceError(f"{self.kind} {self.source!r}: a grabbed frame did not decode")
        if bgr.ndim == 2:
            rgb = cv2.cvtColor(bgr, cv2.COLOR_GRAY2RGB)
        else:
            rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        g = Grabbed(np.ascontiguousarray(rgb, dtype=np.uint8), stamp, self.index)
        self.index += 1
        return g

    def rewind(self) -> bool:
        """Back to the first frame of a file (for ``--loop``)."""
        ok = bool(self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0))
        self.index = 0
        return ok

    def close(self) -> None:
        self.cap.release()
