"""Camera calibration, one model and one file reader for every service: pinhole intrinsics
(:class:`Intrinsics`) and where the camera sits on the hand (``T_ee_camera``).

:func:`read_calibration` reads three spellings of one content (YAML or JSON; JSON is YAML):

1. OpenCV / ROS style (what ``cv2.calibrateCamera`` scripts and ``camera_calibration`` write)::

       width: 800                       # or image_width
       height: 448                      # or image_height
       camera_matrix: [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # or {rows: 3, cols: 3, data: [9 values]}
       dist_coeffs: [k1, k2, p1, p2, k3]                       # or distortion_coefficients: {data: [...]}
       T_ee_camera: [[...4 values...], x4]                     # optional: camera optical frame in the TCP frame, m

2. An OpenCV ``cv::FileStorage`` file (``%YAML:1.0`` with ``!!opencv-matrix`` nodes, or ``.xml``), the
   same names (``camera_matrix``, ``dist_coeffs`` / ``distortion_coefficients``, ``image_width`` /
   ``width``, ...), read with ``cv2.FileStorage``.

3. The pickbus format: ``intrinsics: {width, height, fx, fy, cx, cy, distortion}`` and/or
   ``T_ee_camera`` (a file with only ``T_ee_camera`` gives no intrinsics: perception then takes each
   image's own).

Distortion: OpenCV's coefficient order (plumb_bob k1 k2 p1 p2 k3; 4, 5, 8, 12 or 14 values; empty =
none). Pixels: x right, y down, the optical axis z forward. Unknown top-level keys are refused.
The camera service (``pickbus camera``) publishes what it reads; perception (``--calibration``)
uses the same reader, so one file serves both.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from pickbus.errors import ConfigError
from pickbus.geometry import FloatArray

__all__ = ["Intrinsics", "Calibration", "read_calibration", "rigid_problem", "DISTORTION_LENGTHS"]

DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)
_KNOWN = {"width", "height", "image_width", "image_height", "camera_matrix", "dist_coeffs",
          "distortion_coefficients", "distortion_model", "camera_name", "T_ee_camera", "intrinsics",
          "rectification_matrix", "projection_matrix", "avg_reprojection_error", "calibration_time"}


@dataclasses.dataclass(frozen=True)
class Intrinsics:
    """Pinhole camera, OpenCV convention. width, height, fx, fy, cx, cy in px; distortion in
    OpenCV's order (plumb_bob k1 k2 p1 p2 k3; empty = none)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()

    @property
    def K(self) -> FloatArray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def D(self) -> FloatArray:
        """Distortion vector (5,) (zeros when none)."""
        d = np.zeros(5)
        d[: min(5, len(self.distortion))] = self.distortion[:5]
        return d

    def problem(self) -> str | None:
        """Why these numbers do not describe a usable pinhole camera, or None when they do."""
        vals = (self.fx, self.fy, self.cx, self.cy, *self.distortion)
        if not all(math.isfinite(v) for v in vals):
            return f"non-finite intrinsics {vals}"
        if self.width <= 0 or self.height <= 0:
            return f"image size {self.width}x{self.height} px"
        if not (self.fx > 0 and self.fy > 0):
            return f"focal lengths must be > 0 px, got fx={self.fx} fy={self.fy}"
        if not (0 <= self.cx <= self.width and 0 <= self.cy <= self.height):
            return f"principal point ({self.cx}, {self.cy}) outside the {self.width}x{self.height} image"
        if len(self.distortion) not in DISTORTION_LENGTHS:
            return (f"{len(self.distortion)} distortion coefficients; valid: "
                    f"{', '.join(map(str, DISTORTION_LENGTHS))}")
        return None

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float) -> "Intrinsics":
        """Ideal pinhole with square pixels and the centre at the image centre (e.g. the sim camera)."""
        f = width / 2 / math.tan(math.radians(hfov_deg) / 2)
        return cls(width, height, f, f, width / 2, height / 2)


def rigid_problem(T: FloatArray) -> str | None:
    """Why ``T`` is not a 4x4 rigid transform, or None when it is."""
    if T.shape != (4, 4) or not np.all(np.isfinite(T)) \
            or not np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-6) or not np.allclose(T[3], [0, 0, 0, 1]):
        return "T_ee_camera must be a 4x4 rigid transform"
    return None


@dataclasses.dataclass(frozen=True)
class Calibration:
    """What a calibration file says: ``intrinsics`` (None when the file gives only the mounting) and
    ``T_ee_camera``, the camera optical frame in the TCP frame (4x4, m; None when not given)."""

    intrinsics: Intrinsics | None
    T_ee_camera: FloatArray | None = None


def _matrix(value: Any, where: str, name: str) -> np.ndarray:
    """A nested list, a flat list, or a ``{rows, cols, data}`` mapping as a float array."""
    if isinstance(value, dict):
        if "data" not in value:
            raise ConfigError(f"{where}: {name} as a mapping needs data (and rows, cols)")
        data = np.asarray(value["data"], dtype=float)
        rows, cols = value.get("rows"), value.get("cols")
        if rows is not None and cols is not None:
            if data.size != int(rows) * int(cols):
                raise ConfigError(f"{where}: {name} has {data.size} values for {rows}x{cols}")
            data = data.reshape(int(rows), int(cols))
        return data
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {name} is not a matrix of numbers ({exc})") from None


def _from_mapping(raw: dict[str, Any], where: str) -> Calibration:
    unknown = sorted(set(raw) - _KNOWN)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; expected width, height, camera_matrix, "
                          "dist_coeffs, T_ee_camera (or intrinsics)")
    T: FloatArray | None = None
    if raw.get("T_ee_camera") is not None:
        T = _matrix(raw["T_ee_camera"], where, "T_ee_camera")
        why = rigid_problem(T.reshape(4, 4) if T.size == 16 else T)
        if why:
            raise ConfigError(f"{where}: {why}")
        T = T.reshape(4, 4)
    if "intrinsics" in raw:
        k = raw["intrinsics"]
        need = ("width", "height", "fx", "fy", "cx", "cy")
        if not isinstance(k, dict) or any(n not in k for n in need):
            raise ConfigError(f"{where}: intrinsics needs {', '.join(need)} (+ optional distortion)")
        return Calibration(_checked(Intrinsics(int(k["width"]), int(k["height"]), float(k["fx"]), float(k["fy"]),
                                               float(k["cx"]), float(k["cy"]),
                                               tuple(float(d) for d in k.get("distortion") or ())), where), T)
    if T is not None and not any(n in raw for n in ("width", "image_width", "camera_matrix")):
        return Calibration(None, T)  # the mounting only
    w = raw.get("width", raw.get("image_width"))
    h = raw.get("height", raw.get("image_height"))
    if w is None or h is None or "camera_matrix" not in raw:
        raise ConfigError(f"{where}: needs width, height (or image_width, image_height) and camera_matrix")
    K = _matrix(raw["camera_matrix"], where, "camera_matrix")
    if K.size != 9:
        raise ConfigError(f"{where}: camera_matrix must be 3x3, got {K.size} values")
    K = K.reshape(3, 3)
    dist_raw = raw.get("dist_coeffs", raw.get("distortion_coefficients"))
    dist = () if dist_raw is None else tuple(float(d) for d in _matrix(dist_raw, where, "dist_coeffs").ravel())
    if abs(K[0, 1]) > 1e-9 or abs(K[1, 0]) > 1e-9 or not np.allclose(K[2], [0, 0, 1]):
        raise ConfigError(f"{where}: camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
    return Calibration(_checked(Intrinsics(int(w), int(h), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]),
                                           float(K[1, 2]), dist), where), T)


def _checked(k: Intrinsics, where: str) -> Intrinsics:
    why = k.problem()
    if why:
        raise ConfigError(f"{where}: {why}")
    return k


def _read_filestorage(path: Path) -> dict[str, Any]:
    """An OpenCV FileStorage file (``%YAML:1.0`` / XML) as a plain mapping of its top-level nodes."""
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise ConfigError(f"calibration {path}: OpenCV cannot read it as a FileStorage file")
    try:
        root = fs.root()
        out: dict[str, Any] = {}
        for name in root.keys():
            node = fs.getNode(name)
            mat = node.mat() if node.isMap() else None
            if mat is not None and mat.size:
                out[name] = mat.tolist()
            elif node.isSeq():
                out[name] = [node.at(i).real() for i in range(node.size())]
            elif node.isReal() or node.isInt():
                out[name] = node.real()
            elif node.isString():
                out[name] = node.string()
            else:
                m = node.mat()
                out[name] = m.tolist() if m is not None else None
        return out
    finally:
        fs.release()


def read_calibration(path: str | Path) -> Calibration:
    """Read and check a calibration file (see the module docstring); raises :class:`ConfigError`."""
    p = Path(path)
    where = f"calibration {p}"
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if text.lstrip().startswith("%YAML") or p.suffix.lower() == ".xml":
        raw: Any = _read_filestorage(p)
    else:
        try:
            raw = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{where}: not YAML/JSON ({exc})") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: top level must be a mapping")
    try:
        return _from_mapping(raw, where)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
