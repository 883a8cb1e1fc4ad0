"""Detections: what perception sees from one arm's camera, and turntable predictions.

Poses are ``T_base_block`` (4, 4) in the arm's base frame (m); times are bus-clock seconds.
Needs ``pickbus perception --arm <arm>``.

Every detection is validated before it is kept (:func:`validate`): a known block name, a finite
pose with a proper quaternion, a position inside the cell, a confidence in [0, 1]. Anything else
is skipped and counted on the node (``det_rejected`` and ``det_rejected_<reason>``, reasons in
:data:`REJECT_REASONS`), never raised. Kept: every block's newest sighting (:meth:`Detections.latest`)
and the last ``history`` frames (:meth:`Detections.frames_since`, :meth:`Detections.collect`).

:meth:`Detections.collect` and :meth:`Detections.next_frame` first say what they wait for on the
``detection_demand`` key (frames, from when, until when): perception asks the camera for just those
frames, so a sim with camera demand on (lockstep time) renders only the frames someone looks at.
"""

from __future__ import annotations

import collections
import math
import threading
import time
from typing import Collection, Iterable, NamedTuple

import numpy as np

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.client._wait import wait_for
from pickbus.errors import CodedError
from pickbus.geometry import FloatArray as Arr
from pickbus.v1 import perception_pb2 as P

__all__ = ["Detections", "Block", "Frame", "PerceptionError", "validate", "REJECT_REASONS", "MAX_OMEGA_RAD_S"]

#: Why a detection is skipped (``det_rejected_<reason>``).
REJECT_REASONS = ("name", "not_finite", "quaternion", "out_of_cell", "confidence")
#: A turntable track turning faster than this (rad/s) is not believed.
MAX_OMEGA_RAD_S = 1.0
#: The cell, in an arm's base frame (m): |x|, |y| below this, z in the range.
_CELL_XY_M = 2.0
_CELL_Z_M = (-0.2, 1.5)


class PerceptionError(CodedError):
    """A prediction was not usable. ``code``: ``refused`` (unknown or untracked block; the message
    says why) or ``rejected_<reason>`` (the predicted pose failed :func:`validate`)."""


class Block(NamedTuple):
    name: str           # e.g. "static_blue_2", "dynamic_5"
    kind: str           # "static" | "dynamic" (by where the block is)
    T_base_block: Arr   # (4, 4)
    up_face: str        # "+x" ... "-z": the block axis pointing up
    confidence: float   # 0..1
    stamp_s: float      # bus time of the image


class Frame(NamedTuple):
    """The validated blocks of one processed image, stamped with the image's bus time (s)."""

    stamp_s: float
    blocks: list[Block]


def validate(d: P.BlockDetection, names: Collection[str]) -> tuple[Block | None, str]:
    """``(block, "")`` if the detection is usable, else ``(None, reason)`` with a reason of
    :data:`REJECT_REASONS`; ``names`` are the valid block names."""
    if d.block_id not in names:
        return None, "name"
    p, q = d.pose.position, d.pose.orientation
    if not all(math.isfinite(v) for v in (p.x, p.y, p.z, q.x, q.y, q.z, q.w, d.confidence)):
        return None, "not_finite"
    nq = math.sqrt(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w)
    if not 0.9 < nq < 1.1:
        return None, "quaternion"
    if not (abs(p.x) < _CELL_XY_M and abs(p.y) < _CELL_XY_M and _CELL_Z_M[0] < p.z < _CELL_Z_M[1]):
        return None, "out_of_cell"
    if not 0.0 <= d.confidence <= 1.0:
        return None, "confidence"
    T = matrix_from_pose(d.pose)
    if not np.all(np.isfinite(T)):
        return None, "not_finite"
    kind = "dynamic" if d.kind == P.DYNAMIC else "static"
    return Block(d.block_id, kind, T, d.up_face, float(d.confidence), d.image_stamp_ns * 1e-9), ""


def _world_block_names() -> frozenset[str]:
    from pickbus.world.config import load_world

    return frozenset(s.name for s in load_world().block_specs)


class Detections:
    """Sightings of ``arm``'s camera: every block's newest, the last ``history`` frames, the
    turntable track, and predictions. ``names``: the valid block names (default: the packaged
    world's)."""

    def __init__(self, node: Node, arm: str = "blue", *, names: Iterable[str] | None = None,
                 history: int = 90) -> None:
        self.node = node
        self.arm = arm
        self.names = frozenset(names) if names is not None else _world_block_names()
        self._lock = threading.Lock()
        self._latest: dict[str, Block] = {}
        self._history: collections.deque[Frame] = collections.deque(maxlen=history)
        self._frames = node.subscribe(keys.DETECTIONS, P.BlockDetections, self._on, arm=arm)
        self._track = node.subscribe(keys.TURNTABLE, P.TurntableTrack, queue_size=1, arm=arm)
        self._demand = node.publisher(keys.DETECTION_DEMAND, P.DetectionDemand, arm=arm)

    def demand(self, frames: int, *, after_s: float, until_s: float) -> None:
        """Ask perception for ``frames`` frames stamped in [``after_s``, ``until_s``] (bus s);
        ``frames`` 0 withdraws this node's demand. :meth:`collect` and :meth:`next_frame` call it."""
        self.demand_ns(frames, after_ns=int(after_s * 1e9), until_ns=int(until_s * 1e9))

    def demand_ns(self, frames: int, *, after_ns: int, until_ns: int, requester: str = "") -> None:
        """:meth:`demand` in bus ns; ``requester``: a demand of its own beside the node's
        (``<service>:<requester>``: perception keeps one demand per requester)."""
        who = f"{self.node.service}:{requester}" if requester else self.node.service
        msg = P.DetectionDemand(requester=who, frames=max(0, min(int(frames), 1000)), after_ns=int(after_ns),
                                until_ns=int(until_ns))
        msg.header.stamp_ns = max(1, self.node.clock.now_ns())
        self._demand.put(msg)

    def _valid(self, msg: P.BlockDetections) -> list[Block]:
        good: list[Block] = []
        for d in msg.detections:
            b, why = validate(d, self.names)
            if b is None:
                self.node.counters.inc("det_rejected")
                self.node.counters.inc(f"det_rejected_{why}")
                continue
            good.append(b)
        return good

    def _on(self, msg: P.BlockDetections) -> None:
        good = self._valid(msg)
        with self._lock:
            for b in good:
                self._latest[b.name] = b
            self._history.append(Frame(msg.header.stamp_ns * 1e-9, good))
        self.node.counters.inc("det_frames")

    def latest(self, max_age_s: float | None = None) -> dict[str, Block]:
        """Every block's newest sighting (optionally only those seen within ``max_age_s`` bus seconds)."""
        now = self.node.clock.now()
        with self._lock:
            return {k: b for k, b in self._latest.items() if max_age_s is None or now - b.stamp_s <= max_age_s}

    def next_frame(self, timeout_s: float = 2.0) -> list[Block]:
        """The (validated) blocks of the next processed image after now (bus time)."""
        t0 = self.node.clock.now_ns()
        self.demand(1, after_s=t0 * 1e-9, until_s=t0 * 1e-9 + timeout_s)
        m = wait_for(self.node, self._frames, lambda f: f.header.stamp_ns > t0, timeout_s, "a new detection frame")
        return self._valid(m)

    def frames_since(self, t_s: float) -> list[Frame]:
        """The kept frames stamped at or after bus time ``t_s``, oldest first."""
        with self._lock:
            return [f for f in self._history if f.stamp_s >= t_s]

    def collect(self, frames: int, *, after_s: float, timeout_s: float) -> list[Frame]:
        """Wait for ``frames`` frames stamped at or after ``after_s`` (bus s), at most until bus time
        ``after_s + timeout_s`` (and a wall-time guard against a stalled clock); returns the first
        ``frames`` of them (several may arrive at once), or fewer or none at the timeout."""
        t_end = after_s + timeout_s
        clock = self.node.clock
        self.demand(frames, after_s=after_s, until_s=t_end)
        clock.wait(lambda: len(self.frames_since(after_s)) >= frames, timeout_s=max(0.0, t_end - clock.now()),
                   wall_timeout_s=None if clock.lockstep else 10.0 + timeout_s * 20, on=(self._frames.key,))
        return self.frames_since(after_s)[:frames]

    def turntable(self, max_age_s: float | None = None) -> P.TurntableTrack | None:
        """The tracker's newest estimate (omega, centre, tracked blocks); None before tracking, if
        none arrived within ``max_age_s`` wall seconds, or if its omega is not finite or above
        :data:`MAX_OMEGA_RAD_S`."""
        m = self._track.latest(max_age_s=max_age_s)
        if m is None or not math.isfinite(m.omega_rad_s) or abs(m.omega_rad_s) > MAX_OMEGA_RAD_S:
            return None
        return m

    def predict(self, name: str, t_s: float, *, timeout_s: float = 2.0) -> Block:
        """Where turntable block ``name`` will be at bus time ``t_s``. Raises :class:`PerceptionError`
        (refused, or an unusable pose) or a bus error (no answer within ``timeout_s``)."""
        r = self.node.query(keys.PREDICT, P.PredictRequest(block_id=name, time_ns=int(t_s * 1e9)),
                            P.PredictResponse, arm=self.arm, timeout_s=timeout_s)
        if not r.ok:
            raise PerceptionError("refused", r.message)
        b, why = validate(r.block, self.names)
        if b is None:
            raise PerceptionError(f"rejected_{why}", f"predicted pose of {name} is not usable ({why})")
        return b
