"""An RGB frame as the bytes of a ``CameraImage``: raw RGB8, JPEG (of a quality) or PNG.

One encoder for every producer of camera images (the sim bridge, a real camera, the realism
camera's JPEG, the bench rigs), so a frame means the same bytes wherever it is made. Frames are
(H, W, 3) uint8 RGB; OpenCV encodes BGR, the conversion is here.
"""

from __future__ import annotations

import cv2
import numpy as np
import numpy.typing as npt

from pickbus.v1 import camera_pb2

__all__ = ["ENCODINGS", "encode_rgb", "jpeg_bytes"]

_E = camera_pb2.CameraImage
#: encoding name -> CameraImage.Encoding
ENCODINGS = {"rgb8": _E.RGB8, "jpeg": _E.JPEG, "png": _E.PNG}


def jpeg_bytes(rgb: npt.NDArray[np.uint8], quality: int) -> bytes:
    """JPEG of an RGB frame at ``quality`` (clamped to 1-100); ValueError if OpenCV refuses it."""
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                           [int(cv2.IMWRITE_JPEG_QUALITY), max(1, min(100, int(quality)))])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return bytes(buf.tobytes())


def encode_rgb(rgb: npt.NDArray[np.uint8], encoding: str,
               jpeg_quality: int = 80) -> tuple["camera_pb2.CameraImage.Encoding.ValueType", bytes, int]:
    """(CameraImage encoding, data, step) of an RGB frame as ``encoding`` (rgb8 | jpeg | png; step
    is the row length in bytes for rgb8, 0 otherwise); ValueError for another name or a refusal."""
    if encoding == "rgb8":
        return _E.RGB8, np.ascontiguousarray(rgb).tobytes(), int(rgb.shape[1]) * 3
    if encoding == "jpeg":
        return _E.JPEG, jpeg_bytes(rgb, jpeg_quality), 0
    if encoding == "png":
        ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        if not ok:
            raise ValueError("PNG encoding failed")
        return _E.PNG, bytes(buf.tobytes()), 0
    raise ValueError(f"unknown image encoding {encoding!r}; valid: {', '.join(ENCODINGS)}")
