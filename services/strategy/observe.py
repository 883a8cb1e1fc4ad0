"""What the strategy makes of perception: fused looks, the turntable track and predictions, over
:class:`pickbus.client.Detections` (which validates and counts every detection).

A block's ``kind`` here is by its name (``static_*`` / ``dynamic_*``), not by where it is: a
dynamic block on the stack is still dynamic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pickbus.client import Detections, PerceptionError
from pickbus.client.detections import Block, Frame
from pickbus.errors import PickbusError
from pickbus.geometry import FloatArray as F64, grasp_yaw
from pickbus.v1 import perception_pb2 as P

__all__ = ["BlockView", "look", "look_frames", "collect", "track", "predict", "fuse", "kind_of", "F64", "StackSighting", "stack_from_views",
           "resting_flat"]

@dataclass(frozen=True)
class BlockView:
    """A block fused over the frames of one look: median position (3,), the rotation of the most
    confident frame, the grasp yaw (report eqs. 5-8) of that rotation, frames, last stamp."""

    name: str
    kind: str
    p: F64
    R: F64
    yaw: float
    up_face: str
    n: int
    t_s: float
    spread_m: float


def kind_of(name: str) -> str:
    """``"dynamic"`` or ``"static"``, by the block's name."""
    return "dynamic" if name.startswith("dynamic") else "static"


def look(det: Detections, *, settle_s: float = 0.12, frames: int = 4, timeout_s: float = 1.5,
         kind: str | None = None) -> dict[str, BlockView]:
    """Fuse the blocks seen in ``frames`` images taken after now + ``settle_s`` (bus s; the arm is
    assumed still). Waits up to ``timeout_s`` bus seconds; fewer frames if that is all there is."""
    return look_frames(det, settle_s=settle_s, frames=frames, timeout_s=timeout_s, kind=kind)[1]


def look_frames(det: Detections, *, settle_s: float = 0.12, frames: int = 4, timeout_s: float = 1.5,
                kind: str | None = None) -> tuple[int, dict[str, BlockView]]:
    """:func:`look`, with how many frames arrived: 0 frames says nothing about what is there,
    where frames without a block say it is not in view."""
    got = collect(det, settle_s=settle_s, frames=frames, timeout_s=timeout_s)
    return len(got), fuse(got, kind)


def collect(det: Detections, *, settle_s: float = 0.12, frames: int = 4, timeout_s: float = 1.5) -> list[Frame]:
    """The frames of :func:`look`, unfused (counted ``look_no_frames`` when none came)."""
    got = det.collect(frames, after_s=det.node.clock.now() + settle_s, timeout_s=timeout_s)
    if not got:
        det.node.counters.inc("look_no_frames")
    return got


def track(det: Detections, max_age_s: float = 3.0) -> P.TurntableTrack | None:
    """The newest sane turntable track, if one arrived within ``max_age_s`` wall seconds."""
    return det.turntable(max_age_s=max_age_s)


def predict(det: Detections, name: str, t_s: float) -> Block | None:
    """Predicted pose of turntable block ``name`` at bus time ``t_s``; None if refused or invalid
    (counted ``predict_refused``, ``predict_rejected_<reason>``) or unanswered (``predict_error``)."""
    try:
        return det.predict(name, t_s, timeout_s=2.0)
    except PerceptionError as exc:
        det.node.counters.inc("predict_refused" if exc.code == "refused" else f"predict_{exc.code}")
    except PickbusError:
        det.node.counters.inc("predict_error")
    return None


def fuse(frames: list[Frame], kind: str | None = None) -> dict[str, BlockView]:
    """Per block over ``frames`` (only blocks of ``kind`` by name, if given): median position, the
    most confident rotation (see BlockView)."""
    by: dict[str, list[Block]] = {}
    for f in frames:
        for s in f.blocks:
            if kind is None or kind_of(s.name) == kind:
                by.setdefault(s.name, []).append(s)
    out: dict[str, BlockView] = {}
    for name, ss in by.items():
        P_ = np.array([s.T_base_block[:3, 3] for s in ss])
        p = np.median(P_, axis=0)
        spread = float(np.max(np.linalg.norm(P_ - p, axis=1))) if len(ss) > 1 else 0.0
        best = max(ss, key=lambda s: s.confidence)
        R = best.T_base_block[:3, :3]
        out[name] = BlockView(name, kind_of(name), p, R.copy(), grasp_yaw(R), best.up_face,
                              len(ss), max(s.stamp_s for s in ss), spread)
    return out


@dataclass(frozen=True)
class StackSighting:
    """What looks at the goal platform say about the stack (base frame, m).

    ``standing``: level (1 = on the platform) of the highest block seen resting flat on the stack
    axis at a level's height, 0 if none; ``top`` / ``top_p`` / ``top_yaw``: that block's name,
    corrected centre (3,) and grasp yaw; ``off_stack``: the other blocks seen resting flat away
    from the axis (name -> (centre (3,), grasp yaw)), candidates to pick up again; ``seen``: how
    many blocks the looks saw at all."""

    standing: int
    top: str | None
    top_p: F64 | None
    top_yaw: float | None
    off_stack: dict[str, tuple[F64, float]]
    seen: int


def resting_flat(R: F64, tol: float = 0.97) -> bool:
    """Whether a block at rotation ``R`` (3x3) has a face axis within ~14 deg of vertical."""
    return bool(np.max(np.abs(np.asarray(R, float)[2, :])) > tol)


def stack_from_views(views: dict[str, tuple[F64, F64]], axis_xy: F64, goal_top_z: float, edge: float,
                     axis_tol_m: float = 0.03, level_tol_m: float = 0.015) -> StackSighting:
    """Read the stack from corrected block poses ``views`` (name -> (centre (3,), R (3x3)), base
    frame): a block is on the stack at level k if it rests flat within ``axis_tol_m`` of
    ``axis_xy`` (2,) and its centre is within ``level_tol_m`` of goal_top_z + (k - 0.5) x edge."""
    axis = np.asarray(axis_xy, float)[:2]
    best: tuple[int, str, F64, float] | None = None
    off: dict[str, tuple[F64, float]] = {}
    for name, (p, R) in views.items():
        flat = resting_flat(R)
        k = int(round((float(p[2]) - goal_top_z) / edge + 0.5))
        at_level = k >= 1 and abs(float(p[2]) - (goal_top_z + (k - 0.5) * edge)) < level_tol_m
        if flat and at_level and float(np.linalg.norm(p[:2] - axis)) < axis_tol_m:
            if best is None or k > best[0]:
                best = (k, name, p, grasp_yaw(R))
        elif flat:
            off[name] = (p, grasp_yaw(R))
    if best is None:
        return StackSighting(0, None, None, None, off, len(views))
    return StackSighting(best[0], best[1], best[2], best[3], off, len(views))
