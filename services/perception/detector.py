"""Tag detection (pure): a camera image and its intrinsics -> tag36h11 detections with poses.

Pipeline per image: :func:`decode_image` validates the message (encoding, size, data length,
intrinsics) and gives a grey image, then :class:`TagDetector` runs ``cv2.aruco.ArucoDetector``
(``DICT_APRILTAG_36h11``, sub-pixel corner refinement) and ``cv2.solvePnPGeneric`` with
``SOLVEPNP_IPPE_SQUARE`` on each tag's four corners. IPPE gives up to two poses of a planar square
(the mirror ambiguity); both are kept, best reprojection first, so that the block fusion
(:mod:`.blocks`) can choose with the gravity prior.

Frames and units: ``camera`` is the OpenCV optical frame (x right, y down, z forward); the tag
frame is the cv2.aruco marker frame (origin at the tag centre, x right, y up in the marker image,
z out of the face; see :mod:`pickbus.world.tags`). Poses are 4x4 ``T_camera_tag`` in metres; pixel
quantities are in px. Nothing here touches the bus or the sim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
import cv2
import numpy as np
import numpy.typing as npt

from pickbus.calibration import Intrinsics
from pickbus.errors import CodedError
from pickbus.geometry import FloatArray
from pickbus.v1 import camera_pb2
from pickbus.world.tags import tag_dictionary, tag_object_points

__all__ = [
    "Intrinsics",
    "ImageRejected",
    "REJECT_REASONS",
    "TagPose",
    "TagDetection",
    "TagDetector",
    "decode_image",
    "image_bgr",
    "intrinsics_from_msg",
]

U8Array = npt.NDArray[np.uint8]

#: Why an image can be refused (each is also a counter ``rejected_<reason>`` in the service).
REJECT_REASONS: tuple[str, ...] = (
    "empty",               # no pixels (width or height 0, or no data)
    "bad_encoding",        # encoding unset or unknown
    "decode_failed",       # JPEG / PNG bytes that do not decode
    "size_mismatch",       # data length, step, decoded size or intrinsics size disagree with width x height
    "unexpected_size",     # a size other than the configured camera's
    "missing_intrinsics",  # no intrinsics in the message and none configured
    "bad_intrinsics",      # non-finite or non-positive focal length, centre outside the image
)

#: Smallest and largest accepted image side (px).
MIN_SIDE_PX = 16
MAX_SIDE_PX = 8192


class ImageRejected(CodedError):
    """An image that cannot be processed. ``code`` is one of :data:`REJECT_REASONS`."""


def intrinsics_from_msg(msg: camera_pb2.CameraImage) -> Intrinsics | None:
    """The intrinsics carried by an image message, or None if the field is absent or all zero."""
    if not msg.HasField("intrinsics"):
        return None
    k = msg.intrinsics
    if k.fx == 0 and k.fy == 0 and k.cx == 0 and k.cy == 0:
        return None
    return Intrinsics(int(k.width), int(k.height), float(k.fx), float(k.fy), float(k.cx), float(k.cy),
                      tuple(float(d) for d in k.distortion))


def decode_image(
    msg: camera_pb2.CameraImage,
    *,
    intrinsics: Intrinsics | None = None,
    expected_size: tuple[int, int] | None = None,
) -> tuple[U8Array, Intrinsics]:
    """Validate and decode ``msg`` into ``(grey (H, W) uint8, intrinsics)``.

    intrinsics: configured calibration; when given it is used instead of the message's (a real,
        calibrated camera), else the message must carry intrinsics.
    expected_size: ``(width, height)`` the camera must have (px), or None to accept any sane size.
    Raises :class:`ImageRejected` with a reason from :data:`REJECT_REASONS` and a readable message.
    """
    w, h = int(msg.width), int(msg.height)
    if w == 0 or h == 0 or len(msg.data) == 0:
        raise ImageRejected("empty", f"image has {w}x{h} px and {len(msg.data)} bytes")
    if not (MIN_SIDE_PX <= w <= MAX_SIDE_PX and MIN_SIDE_PX <= h <= MAX_SIDE_PX):
        raise ImageRejected("size_mismatch", f"{w}x{h} px is outside {MIN_SIDE_PX}..{MAX_SIDE_PX} per side")
    if expected_size is not None and (w, h) != tuple(expected_size):
        raise ImageRejected("unexpected_size", f"{w}x{h} px, the camera is configured as "
                                               f"{expected_size[0]}x{expected_size[1]}")
    K = intrinsics if intrinsics is not None else intrinsics_from_msg(msg)
    if K is None:
        raise ImageRejected("missing_intrinsics", "the image carries no intrinsics and none are configured")
    if (K.width, K.height) != (w, h):
        raise ImageRejected("size_mismatch", f"image is {w}x{h} px but the intrinsics are for {K.width}x{K.height}")
    why = K.problem()
    if why:
        raise ImageRejected("bad_intrinsics", why)
    enc = msg.encoding
    E = camera_pb2.CameraImage
    if enc == E.RGB8:
        step = int(msg.step) or w * 3
        if step < w * 3:
            raise ImageRejected("size_mismatch", f"RGB8 step {step} < width x 3 = {w * 3}")
        if len(msg.data) != step * h:
            raise ImageRejected("size_mismatch", f"RGB8 data has {len(msg.data)} bytes, {w}x{h} at step "
                                                 f"{step} needs {step * h}")
        buf = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, step)[:, : w * 3].reshape(h, w, 3)
        grey = cv2.cvtColor(buf, cv2.COLOR_RGB2GRAY)
    elif enc in (E.JPEG, E.PNG):
        arr = np.frombuffer(msg.data, dtype=np.uint8)
        decoded = cv2.imdecode(arr, cv2.IMREAD_GRAYSCALE)
        if decoded is None:
            raise ImageRejected("decode_failed", f"{E.Encoding.Name(enc)} data ({len(msg.data)} bytes) does not decode")
        if decoded.shape[:2] != (h, w):
            raise ImageRejected("size_mismatch", f"decoded {E.Encoding.Name(enc)} is {decoded.shape[1]}x"
                                                 f"{decoded.shape[0]} px, the message says {w}x{h}")
        grey = decoded
    else:
        raise ImageRejected("bad_encoding", f"encoding {enc} is not one of RGB8, JPEG, PNG")
    return np.ascontiguousarray(grey, dtype=np.uint8), K


def image_bgr(msg: camera_pb2.CameraImage) -> U8Array | None:
    """(H, W, 3) BGR copy of an image that :func:`decode_image` accepted (for drawing), or None."""
    E = camera_pb2.CameraImage
    w, h = int(msg.width), int(msg.height)
    if msg.encoding == E.RGB8:
        step = int(msg.step) or w * 3
        if len(msg.data) != step * h:
            return None
        buf = np.frombuffer(msg.data, dtype=np.uint8).reshape(h, step)[:, : w * 3].reshape(h, w, 3)
        return np.ascontiguousarray(cv2.cvtColor(buf, cv2.COLOR_RGB2BGR))
    if msg.encoding in (E.JPEG, E.PNG):
        out = cv2.imdecode(np.frombuffer(msg.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        return None if out is None else np.asarray(out, dtype=np.uint8)
    return None


@dataclass(frozen=True)
class TagPose:
    """One PnP solution: ``T_camera_tag`` (4x4, m) and its RMS reprojection error (px)."""

    T_camera_tag: FloatArray
    reproj_err_px: float


@dataclass(frozen=True)
class TagDetection:
    """One detected tag: id, refined corners (4, 2) px in cv2.aruco order (TL, TR, BR, BL of the
    marker), and the IPPE pose candidates, lowest reprojection error first (1 or 2)."""

    tag_id: int
    corners_px: FloatArray
    candidates: tuple[TagPose, ...]
    side_px: float  #: mean side length of the quadrilateral (px)
    edge_margin_px: float  #: smallest distance of a corner to the image border (px)
    compactness: float = 1.0  #: quad area / side_px^2: ~1 face-on, ~cos(viewing angle) when oblique
    corners_norm: FloatArray | None = None  #: (4, 2) undistorted normalised coordinates (x/z, y/z)
    focal_px: float = 1.0  #: mean focal length (px), to express normalised residuals in px

    @property
    def area_px(self) -> float:
        """Area of the corner quadrilateral (px^2)."""
        return self.compactness * self.side_px ** 2

    @property
    def best(self) -> TagPose:
        """The lowest-reprojection-error pose."""
        return self.candidates[0]

    @property
    def ambiguity(self) -> float:
        """Reprojection error ratio best / second (0 = unambiguous, 1 = both fit equally)."""
        if len(self.candidates) < 2 or self.candidates[1].reproj_err_px <= 0:
            return 0.0
        return float(self.candidates[0].reproj_err_px / self.candidates[1].reproj_err_px)


def _pose_matrix(rvec: npt.ArrayLike, tvec: npt.ArrayLike) -> FloatArray:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(tvec, dtype=np.float64).reshape(3)
    return T


@dataclass
class TagDetector:
    """cv2.aruco tag36h11 detector with sub-pixel corners and IPPE_SQUARE poses.

    tag_edge: edge of the tag's black square (m), e.g. ``world.tags.edge``.
    valid_ids: tag ids that exist in the world (others are dropped and counted in
        :attr:`unknown_ids`); None accepts every id of the family.
    min_side_px: tags smaller than this are dropped (too few pixels for a pose).
    min_compactness: tags seen more obliquely than this (quad area / mean side^2, about the cosine of
        the viewing angle) are dropped: their corners are too imprecise for a pose.
    min_extent_px: likewise tags whose quad is thinner than this (area / longest side, px): fewer than
        about 2 px per tag cell across (grazing views of side faces).
    min_margin_px: tags with a corner closer than this to the image border are dropped (clipped).
    """

    tag_edge: float
    valid_ids: frozenset[int] | None = None
    min_side_px: float = 10.0
    min_compactness: float = 0.3
    min_extent_px: float = 18.0
    min_margin_px: float = 2.0
    subpix_win: int = 3
    unknown_ids: int = field(default=0, init=False)
    small_tags: int = field(default=0, init=False)
    oblique_tags: int = field(default=0, init=False)
    border_tags: int = field(default=0, init=False)

    def __post_init__(self) -> None:
        if not self.tag_edge > 0:
            raise ValueError(f"tag_edge must be > 0 m, got {self.tag_edge}")
        p = cv2.aruco.DetectorParameters()
        p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        p.cornerRefinementWinSize = self.subpix_win
        p.cornerRefinementMaxIterations = 50
        p.cornerRefinementMinAccuracy = 0.01
        # marker perimeter between ~40 px and the whole image (rates are relative to max(W, H))
        p.minMarkerPerimeterRate = 0.04
        p.maxMarkerPerimeterRate = 4.0
        # candidates touching the image edge are kept (the default 3 px loses tags whose white quiet
        # zone runs out of the image even though the black square is fully inside)
        p.minDistanceToBorder = 0
        self._aruco = cv2.aruco.ArucoDetector(tag_dictionary(), p)
        self._obj = tag_object_points(self.tag_edge).astype(np.float64)

    def detect(self, grey: U8Array, K: Intrinsics) -> list[TagDetection]:
        """Tags in a grey (H, W) uint8 image with intrinsics ``K``; sorted by tag id."""
        corners, ids, _rejected = self._aruco.detectMarkers(grey)
        out: list[TagDetection] = []
        if ids is None or len(ids) == 0:
            return out
        Km, D = K.K, K.D
        h, w = grey.shape[:2]
        for c, i in zip(corners, ids.reshape(-1)):
            tag_id = int(i)
            if self.valid_ids is not None and tag_id not in self.valid_ids:
                self.unknown_ids += 1
                continue
            pts = np.asarray(c, dtype=np.float64).reshape(4, 2)
            sides = np.linalg.norm(pts - np.roll(pts, -1, axis=0), axis=1)
            side = float(sides.mean())
            if side < self.min_side_px:
                self.small_tags += 1
                continue
            x, y = pts[:, 0], pts[:, 1]
            area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
            compact = area / (side * side)
            if compact < self.min_compactness or area / float(sides.max()) < self.min_extent_px:
                self.oblique_tags += 1
                continue
            n, rvecs, tvecs, errs = cv2.solvePnPGeneric(self._obj, pts, Km, D, flags=cv2.SOLVEPNP_IPPE_SQUARE)
            if n == 0:
                continue
            cands = []
            for k in range(int(n)):
                T = _pose_matrix(rvecs[k], tvecs[k])
                if T[2, 3] <= 0 or not np.all(np.isfinite(T)):
                    continue
                cands.append(TagPose(T, float(np.asarray(errs).reshape(-1)[k])))
            if not cands:
                continue
            cands.sort(key=lambda tp: tp.reproj_err_px)
            margin = float(min(pts[:, 0].min(), pts[:, 1].min(), w - 1 - pts[:, 0].max(), h - 1 - pts[:, 1].max()))
            if margin < self.min_margin_px:
                self.border_tags += 1
                continue
            norm = cv2.undistortPoints(pts.reshape(-1, 1, 2), Km, D).reshape(4, 2).astype(np.float64)
            out.append(TagDetection(tag_id, pts, tuple(cands), side, margin, compact, norm, 0.5 * (K.fx + K.fy)))
        out.sort(key=lambda d: d.tag_id)
        return out
