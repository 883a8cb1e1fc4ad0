"""The turntable as the strategy sees it: the perception tracker's angular velocity and centre,
plus the strategy's own corrected sightings of each block, propagated rigidly with the disk.

For a block last seen (corrected) at ``p_k`` at time ``t_k``::

    p(t)   = c + Rz(omega (t - t_k)) (p_k - c)
    yaw(t) = yaw_k + omega (t - t_k)

``omega`` (rad/s, CCW +) and ``c`` come from the tracker (``TurntableTrack``), never from the
world config's nominal speed; ``p_k`` are the strategy's own looks corrected with the camera
calibration (the tracker's centre too, with the pose of the camera that observed it).

The tracker's omega is taken only when it agrees with what the strategy's own arc looks say
(:class:`.spin.OwnSpin`, from the frames of each look): a tracker whose window holds frames from
before this strategy started (a swap, see :mod:`.spin`) can be far off with a small sigma; then
the own looks' omega is the model's (counter ``omega_track_rejected``) until the two agree again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from pickbus.client import Detections
from pickbus.client.detections import Frame
from pickbus.geometry import grasp_yaw
from pickbus.v1 import perception_pb2 as P

from .calibration import CameraCorrection
from .geometry import F64
from .observe import BlockView, track
from .spin import OwnSpin, Spin, agree

__all__ = ["DiskBlock", "TurntableModel"]


@dataclass(frozen=True)
class DiskBlock:
    """A block's corrected centre ``p`` (3,) and grasp yaw at time ``t_s``."""

    name: str
    p: F64
    yaw: float
    t_s: float


def _rz(a: float) -> F64:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s], [s, c]])


@dataclass
class TurntableModel:
    """Disk motion + block sightings (see the module doc). ``omega`` None until tracked."""

    centre: F64
    omega: float | None = None
    omega_std: float = math.inf
    blocks: dict[str, DiskBlock] = field(default_factory=dict)
    gone: set[str] = field(default_factory=set)
    misses: dict[str, int] = field(default_factory=dict)
    t_look: float = -math.inf  #: bus s of the last look at the whole arc (:func:`~.predictive.observe_turntable`)
    spin: OwnSpin = field(default_factory=OwnSpin)  #: omega from the strategy's own looks
    omega_source: str = ""  #: "track" | "own looks" | "" (none yet)
    rejected_tracks: int = 0  #: tracks not taken: their omega disagreed with the own looks'

    def update_track(self, perceiver: Detections, corr: CameraCorrection, T_bc: F64 | None, now_s: float) -> bool:
        """:meth:`take_track` of the newest track; True if omega is known now."""
        return self.take_track(track(perceiver), corr, T_bc, now_s)

    def take_track(self, tr: P.TurntableTrack | None, corr: CameraCorrection, T_bc: F64 | None, now_s: float) -> bool:
        """Omega and the centre from ``tr`` when its omega agrees with the own looks' (or there is
        no own estimate yet), else omega from the own looks; True if omega is known now."""
        own = self.spin.estimate(now_s)
        usable = tr is not None and math.isfinite(tr.omega_std_rad_s) and tr.omega_std_rad_s <= 0.01
        if tr is not None and usable and (own is None or agree(own, tr.omega_rad_s, tr.omega_std_rad_s)):
            self.omega, self.omega_std, self.omega_source = float(tr.omega_rad_s), float(tr.omega_std_rad_s), "track"
            c = np.array([tr.centre_base.x, tr.centre_base.y, tr.centre_base.z])
            if np.all(np.isfinite(c)) and float(np.linalg.norm(c[:2] - self.centre[:2])) < 0.05:
                self.centre = corr.correct(c, T_bc) if T_bc is not None else c
            return True
        if usable:
            self.rejected_tracks += 1
        return self._take_own(own)

    def _take_own(self, own: Spin | None) -> bool:
        if own is None or not math.isfinite(own.std) or own.std > 0.01:
            return self.omega is not None
        self.omega, self.omega_std, self.omega_source = own.omega, own.std, "own looks"
        return True

    def add_frames(self, frames: list[Frame], corr: CameraCorrection, T_bc: F64, surface_z: float,
                   edge: float) -> int:
        """Record the angle about the disk centre of every dynamic block resting on the disk in each
        frame of an arc look (for :attr:`spin`); returns how many sightings."""
        n = 0
        for f in frames:
            for b in f.blocks:
                if not b.name.startswith("dynamic") or b.name in self.gone:
                    continue
                p = corr.correct(b.T_base_block[:3, 3], T_bc)
                if abs(p[2] - (surface_z + 0.5 * edge)) > 0.02:
                    continue
                d = p[:2] - self.centre[:2]
                self.spin.add(b.name, f.stamp_s, math.atan2(float(d[1]), float(d[0])))
                n += 1
        return n

    def add_views(self, views: dict[str, BlockView], corr: CameraCorrection, T_bc: F64, surface_z: float,
                  edge: float) -> int:
        """Record corrected sightings of blocks resting on the disk; returns how many."""
        n = 0
        for name, v in views.items():
            if v.kind != "dynamic" or name in self.gone:
                continue
            p = corr.correct(v.p, T_bc)
            if abs(p[2] - (surface_z + 0.5 * edge)) > 0.02:
                continue  # lifted, held, or tumbling
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = v.R, v.p
            Tc = corr.correct_pose(T, T_bc)
            self.blocks[name] = DiskBlock(name, p, grasp_yaw(Tc[:3, :3]), v.t_s)
            n += 1
        return n

    def forget(self, name: str) -> None:
        """The block left the disk (taken): never a target again."""
        self.blocks.pop(name, None)
        self.gone.add(name)

    def missed(self, name: str, limit: int = 2) -> None:
        """The block was not where predicted: drop its sighting; after ``limit`` misses, forget it."""
        self.blocks.pop(name, None)
        self.misses[name] = self.misses.get(name, 0) + 1
        if self.misses[name] >= limit:
            self.gone.add(name)

    def predict(self, name: str, t_s: float) -> tuple[F64, float] | None:
        """(centre (3,), grasp yaw) of ``name`` at bus time ``t_s``; None if unknown."""
        b = self.blocks.get(name)
        if b is None or self.omega is None:
            return None
        a = self.omega * (t_s - b.t_s)
        xy = self.centre[:2] + _rz(a) @ (b.p[:2] - self.centre[:2])
        return np.array([xy[0], xy[1], b.p[2]]), b.yaw + a

    def radius(self, name: str) -> float:
        b = self.blocks[name]
        return float(np.linalg.norm(b.p[:2] - self.centre[:2]))

    def angle(self, name: str, t_s: float) -> float:
        pr = self.predict(name, t_s)
        assert pr is not None
        d = pr[0][:2] - self.centre[:2]
        return math.atan2(float(d[1]), float(d[0]))
