"""A seeded sim cell with IK-driven viewpoints that renders the camera together with the truth.

Used by ``pickbus bench perception`` and the perception tests; it reads the sim truth, so only
benches and tests may use it (production code never imports :mod:`pickbus.testing`).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import numpy.typing as npt  # noqa: E402

from bridge.sim.physics import SimCell  # noqa: E402
from pickbus.kin.ik import make_solver  # noqa: E402
from pickbus.kin.panda import PandaModel  # noqa: E402
from pickbus.kin.poses import top_down_pose  # noqa: E402
from pickbus.geometry import FloatArray, up_face  # noqa: E402
from services.perception.detector import Intrinsics  # noqa: E402
from pickbus.world.config import FACES, WorldConfig  # noqa: E402
from pickbus.world.tags import T_block_tag, tag_object_points  # noqa: E402

__all__ = ["SimRig", "View"]


@dataclass
class View:
    """One rendered camera view with the arm joints ``q`` (rad), its stamp (ns) and the truth."""

    category: str  # "spot" | "hover" | "turntable"
    label: str
    rgb: npt.NDArray[np.uint8]
    q: FloatArray
    stamp_ns: int
    K: Intrinsics
    truth_base: dict[int, FloatArray]  # block id -> T_base_block
    visible: set[int]

    @property
    def grey(self) -> npt.NDArray[np.uint8]:
        """The image in grey levels (H, W) uint8, as perception's pipeline takes it."""
        return grey(self.rgb)


def grey(rgb: npt.NDArray[np.uint8]) -> npt.NDArray[np.uint8]:
    """An (H, W, 3) RGB image as (H, W) uint8 grey levels."""
    return np.asarray(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), dtype=np.uint8)


class SimRig:
    """One seeded sim cell with IK-driven viewpoints, for the benchmark and tests (reads truth).

    :meth:`tcp_pose` builds top-down TCP poses, :meth:`move` drives the arm there and lets the
    servos settle, :meth:`capture` renders the camera together with the truth and the set of blocks
    whose up face is fully in view (2 px from the border). ``perturb`` applies the world's hidden perturbation (camera
    mounting, platform heights, turntable speed and centre).
    """

    def __init__(self, world: WorldConfig, seed: int, team: str, perturb: bool = False) -> None:
        self.world = world
        self.team = team
        self.cell = SimCell(world, seed=seed, teams=(team,), perturb=perturb)
        self.arm = self.cell.arm(team)
        self.ik = make_solver("production", PandaModel.from_world(world))
        self.T_base_world = np.linalg.inv(world.T_world_base(team))
        fx, fy, cx, cy, w, h = self.cell.camera_intrinsics(team)
        self.K = Intrinsics(w, h, fx, fy, cx, cy)
        self._seg: mujoco.Renderer | None = None
        self.cam_offset = world.T_ee_camera[:3, 3]

    def close(self) -> None:
        if self._seg is not None:
            self._seg.close()
        self.cell.close()

    def tcp_pose(self, x: float, y: float, z: float, yaw: float, camera_centred: bool) -> FloatArray:
        """Top-down ``T_base_tcp`` at (x, y, z), optionally shifted so the camera is above (x, y)."""
        T = top_down_pose(x, y, z, yaw)
        if camera_centred:
            off = T[:3, :3] @ self.cam_offset
            T[:2, 3] -= off[:2]
        return T

    def move(self, T_base_tcp: FloatArray, settle_s: float = 2.0) -> bool:
        """Drive the arm to ``T_base_tcp`` (IK from the current q, then from neutral) and let it settle.

        Steps the sim up to ``settle_s`` s; False if no IK solution was found (the arm is not moved).
        """
        r = self.ik.solve(T_base_tcp, self.arm.q())
        if not r.ok:
            r = self.ik.solve(T_base_tcp, self.world.panda.q_neutral)
        if not r.ok:
            return False
        self.arm.set_position_target(r.q)
        dt = self.cell.timestep
        for _ in range(int(settle_s / dt / 50)):
            self.cell.step(50)
            if np.abs(self.arm.q() - r.q).max() < 2e-4 and np.abs(self.arm.dq()).max() < 2e-3:
                break
        return True

    def truth_base(self) -> dict[int, FloatArray]:
        """Block id -> true ``T_base_block`` (4x4, m) in this team's base frame."""
        return {b.block_id: self.T_base_world @ b.T_world_block for b in self.cell.truth()}

    def _segmentation(self) -> npt.NDArray[np.int32]:
        c = self.cell
        if self._seg is None:
            self._seg = mujoco.Renderer(c.model, height=self.K.height, width=self.K.width)
            self._seg.enable_segmentation_rendering()
        cam = c.arm(self.team).index.camera
        c.hand_pose_world(self.team)  # brings kinematics up to date
        self._seg.update_scene(c.data, camera=cam)
        return np.asarray(self._seg.render()[..., 0], dtype=np.int32)  # geom ids (objtype = geom)

    def visible_top_faces(self, truth_world: dict[int, FloatArray]) -> set[int]:
        """Blocks whose true up-face tag is fully in view, facing the camera and unoccluded."""
        c, w = self.cell, self.world
        T_cw = np.linalg.inv(c.T_world_camera(self.team))
        seg: npt.NDArray[np.int32] | None = None
        obj = tag_object_points(w.tags.edge)
        g = np.linspace(-0.4, 0.4, 5) * w.tags.edge
        samples = np.array([[x, y, 0.0] for x in g for y in g])
        out: set[int] = set()
        for bid, T_wb in truth_world.items():
            face = FACES.index(up_face(T_wb))
            T_ct = T_cw @ T_wb @ T_block_tag(face, w.blocks.edge)
            pts = (T_ct[:3, :3] @ obj.T).T + T_ct[:3, 3]
            if np.any(pts[:, 2] < 0.03) or float(T_ct[:3, 2] @ T_ct[:3, 3]) >= 0:
                continue
            K = self.K
            uv = pts[:, :2] / pts[:, 2:3] * [K.fx, K.fy] + [K.cx, K.cy]
            if np.any(uv < 2) or np.any(uv[:, 0] > K.width - 3) or np.any(uv[:, 1] > K.height - 3):
                continue
            if seg is None:
                seg = self._segmentation()
            sp = (T_ct[:3, :3] @ samples.T).T + T_ct[:3, 3]
            su = np.round(sp[:, :2] / sp[:, 2:3] * [K.fx, K.fy] + [K.cx, K.cy]).astype(int)
            hits = seg[su[:, 1], su[:, 0]] == int(c.index.block_geom[bid])
            if hits.mean() >= 0.95:
                out.add(bid)
        return out

    def capture(self, category: str, label: str) -> View:
        """Render the camera now, with the truth and the blocks whose up face is in view."""
        c = self.cell
        truth_world = {b.block_id: b.T_world_block for b in c.truth()}
        rgb = np.array(c.render_camera(self.team))
        return View(category, label, rgb, self.arm.q().copy(), int(round(c.time * 1e9)), self.K,
                     {k: self.T_base_world @ v for k, v in truth_world.items()}, self.visible_top_faces(truth_world))
