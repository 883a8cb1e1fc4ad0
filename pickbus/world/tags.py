"""AprilTags (tag36h11) on the cube faces: textures, and where each tag sits on its block.

Texture of one face (``texture_px`` square): the tag's black square spans ``tags.edge`` of the
``blocks.edge`` face, centred; around it a white border one tag cell wide (the tag's own quiet
zone, 1/8 of the tag edge); the rest of the face in the block colour. Pixels are area-sampled so
the edges sit at their exact metric position.

Tag frame (OpenCV / cv2.aruco marker convention, as solvePnP with :func:`tag_object_points`
implies): origin at the tag centre, x to the right and y up in the marker image, z out of the face.
:func:`T_block_tag` gives it in the block frame for each face (index into :data:`FACES`); the
mapping was measured by rendering MuJoCo cube textures (see ``tests/bus/test_physics.py``): texture
slot k of ``cubefiles`` (right, left, up, down, front, back) lands on face k (+x, -x, +y, -y, +z, -z).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from pickbus.assets import cache_dir
from pickbus.errors import AssetError, ConfigError
from pickbus.geometry import FloatArray
from pickbus.world.config import FACES, WorldConfig, load_world

__all__ = [
    "R_BLOCK_TAG",
    "T_block_tag",
    "block_tag_transforms",
    "tag_dictionary",
    "tag_object_points",
    "tag_bits",
    "face_image",
    "face_texture_path",
    "block_texture_paths",
    "generate_tag_textures",
]


#: Rotation of the tag frame in the block frame, per face (columns: tag x, y, z in the block frame).
#: Measured: MuJoCo maps cube-texture images like OpenGL cube maps (image right/up -> these axes).
R_BLOCK_TAG: dict[str, tuple[tuple[int, int, int], ...]] = {
    "+x": ((0, 0, 1), (0, 1, 0), (-1, 0, 0)),
    "-x": ((0, 0, -1), (0, 1, 0), (1, 0, 0)),
    "+y": ((1, 0, 0), (0, 0, 1), (0, -1, 0)),
    "-y": ((1, 0, 0), (0, 0, -1), (0, 1, 0)),
    "+z": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "-z": ((-1, 0, 0), (0, 1, 0), (0, 0, -1)),
}

_SUPERSAMPLE = 4


def T_block_tag(face: int, block_edge: float) -> FloatArray:
    """4x4 pose of the tag on ``face`` (index into FACES) in the block frame (centre of the cube)."""
    if not 0 <= face < len(FACES):
        raise ConfigError(f"face {face} out of range; valid: 0..5 ({', '.join(FACES)})")
    T = np.eye(4)
    T[:3, :3] = np.array(R_BLOCK_TAG[FACES[face]], dtype=float)
    T[:3, 3] = T[:3, 2] * block_edge / 2
    return T


def block_tag_transforms(block_edge: float) -> FloatArray:
    """(6, 4, 4): :func:`T_block_tag` for every face in FACES order."""
    return np.stack([T_block_tag(f, block_edge) for f in range(len(FACES))])


def tag_dictionary() -> cv2.aruco.Dictionary:
    """The cv2.aruco tag36h11 dictionary."""
    return cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)


def tag_object_points(tag_edge: float) -> FloatArray:
    """(4, 3) tag corners in the tag frame, in cv2.aruco corner order (TL, TR, BR, BL), m.

    Use with ``cv2.solvePnP(..., flags=cv2.SOLVEPNP_IPPE_SQUARE)`` to get T_camera_tag.
    """
    h = tag_edge / 2
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


def tag_bits(tag_id: int) -> npt.NDArray[np.uint8]:
    """(8, 8) cells of the tag's black square: 0 black, 255 white (black border included)."""
    return np.asarray(cv2.aruco.generateImageMarker(tag_dictionary(), int(tag_id), 8, borderBits=1))


def face_image(
    tag_id: int, rgb: tuple[float, float, float], px: int, tag_edge: float, block_edge: float
) -> npt.NDArray[np.uint8]:
    """(px, px, 3) uint8 RGB texture of one cube face carrying ``tag_id`` (see module doc)."""
    bits = tag_bits(tag_id).astype(np.float64) / 255.0
    n = px * _SUPERSAMPLE
    # sample centres in units of tag cells, origin at the tag's top-left corner, y down the image
    cell = tag_edge / 8
    u = ((np.arange(n) + 0.5) / n - 0.5) * block_edge / cell + 4.0
    ci = np.floor(u).astype(int)
    row, col = np.meshgrid(ci, ci, indexing="ij")
    inside = (row >= 0) & (row < 8) & (col >= 0) & (col < 8)
    border = (row >= -1) & (row < 9) & (col >= -1) & (col < 9) & ~inside
    colour = np.asarray(rgb, dtype=np.float64)
    img = np.broadcast_to(colour, (n, n, 3)).copy()
    img[border] = 1.0
    vals = bits[np.clip(row, 0, 7), np.clip(col, 0, 7)]
    img[inside] = vals[inside][:, None]
    img = img.reshape(px, _SUPERSAMPLE, px, _SUPERSAMPLE, 3).mean(axis=(1, 3))
    out: npt.NDArray[np.uint8] = np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)
    return out


def _tag_dir() -> Path:
    d = cache_dir() / "tags"
    d.mkdir(parents=True, exist_ok=True)
    return d


def face_texture_path(world: WorldConfig, block_id: int, face: int, force: bool = False) -> Path:
    """PNG of ``block_id``'s ``face`` in the tag cache, written first if missing (or ``force``)."""
    tag_id = world.face_tags(block_id)[face]
    rgb = world.block_rgb(block_id)
    hexrgb = "".join(f"{int(round(c * 255)):02x}" for c in rgb)
    t = world.tags
    name = f"{t.family}_{tag_id:03d}_{hexrgb}_{t.texture_px}px_{t.edge * 1e4:.0f}in{world.blocks.edge * 1e4:.0f}.png"
    path = _tag_dir() / name
    if force or not path.is_file():
        img = face_image(tag_id, rgb, t.texture_px, t.edge, world.blocks.edge)
        fd, tmp = tempfile.mkstemp(suffix=".png", dir=path.parent)
        os.close(fd)
        try:
            if not cv2.imwrite(tmp, cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
                raise AssetError(f"could not write tag texture {tmp}")
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
    return path


def block_texture_paths(world: WorldConfig, block_id: int) -> list[Path]:
    """The six face PNGs of ``block_id`` in FACES order (= MuJoCo ``cubefiles`` order)."""
    return [face_texture_path(world, block_id, f) for f in range(len(FACES))]


def generate_tag_textures(force: bool = False, world: WorldConfig | None = None) -> Path:
    """Write every face texture of ``world`` (default: the packaged one); returns the folder.

    Idempotent: existing files are kept unless ``force``.
    """
    w = world if world is not None else load_world()
    for b in w.block_specs:
        for f in range(len(FACES)):
            face_texture_path(w, b.block_id, f, force=force)
    return _tag_dir()
