"""The challenge world drawn from what the bus carries: the overview video off the sim's critical path.

:class:`SceneVideo` writes an MP4 of the fixed overview camera from the bus, without the sim
rendering a frame: it takes the sim's ground truth (``sim/truth``: block poses and the turntable
angle, 10 Hz sim time) and each arm's ``joint_state`` and ``gripper_state``, and at every
``1 / fps`` s of sim time draws that scene in a MuJoCo model of its own (the same world and seed:
:meth:`bridge.sim.physics.SimCell.pose_scene`, no physics). The Zenoh callbacks only decode and
queue a :class:`SceneState` (a few hundred bytes); a thread of its own renders and encodes, on the
machine's other core, so a lockstep match never waits for its video (``pickbus match --video``,
``pickbus demo``: the sim's overview renders were a quarter of the demo's wall time). It is no
lockstep participant: it keeps up when it can and catches up at the end (:meth:`SceneVideo.close`
drains the queue); the queue holds at most the match's frames.

Like the referee it reads ground truth; it is a viewer, never an input to perception or a strategy.
The arms are drawn at the joint state received last before each truth (at most one state period,
10 ms under lockstep, older). Frames: at most the truth's rate (``fps`` above 10 gives 10).
"""

from __future__ import annotations

import functools
import logging
import os
import queue
import threading
from pathlib import Path
from typing import Any, Mapping, NamedTuple

os.environ.setdefault("MUJOCO_GL", "egl")

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from bridge.sim.physics import SimCell  # noqa: E402
from pickbus.bus import keys  # noqa: E402
from pickbus.bus.node import Node  # noqa: E402
from pickbus.geometry import quat_wxyz_from_xyzw  # noqa: E402
from pickbus.log import kv  # noqa: E402
from pickbus.v1 import robot_pb2, sim_pb2  # noqa: E402
from pickbus.world.config import WorldConfig  # noqa: E402

__all__ = ["SceneState", "SceneVideo", "scene_state"]

_log = logging.getLogger("pickbus.video")


class SceneState(NamedTuple):
    """What one overview frame shows: at sim ``stamp_ns``, blocks (id -> position m, quaternion
    wxyz), the turntable angle (rad) and each arm's (7 joint angles rad, gripper width m)."""

    stamp_ns: int
    blocks: dict[int, tuple[tuple[float, float, float], tuple[float, float, float, float]]]
    turntable_rad: float
    arms: dict[str, tuple[tuple[float, ...], float]]


def scene_state(ids: Mapping[str, int], truth: sim_pb2.SimTruth,
                arms: dict[str, tuple[tuple[float, ...], float]]) -> SceneState:
    """The :class:`SceneState` of a truth message and the arms' latest joint angles and widths;
    ``ids``: block name (the truth's ``block_id``) -> block id."""
    blocks = {}
    for b in truth.blocks:
        bid = ids.get(b.block_id)
        if bid is not None:
            p, o = b.pose.position, b.pose.orientation
            blocks[bid] = ((p.x, p.y, p.z), quat_wxyz_from_xyzw((o.x, o.y, o.z, o.w)))
    return SceneState(int(truth.header.stamp_ns), blocks, float(truth.turntable_angle_rad), dict(arms))


class SceneVideo:
    """An MP4 at ``path`` of the overview camera, ``fps`` frames per sim second, drawn from the bus
    (see the module doc). :meth:`attach` subscribes on a node; :meth:`close` finishes the file."""

    def __init__(self, path: str | Path, fps: float, world: WorldConfig, seed: int, teams: tuple[str, ...],
                 perturb: bool = False) -> None:
        self.path = Path(path)
        self.fps = min(float(fps), 10.0)
        self.world, self.seed, self.teams, self.perturb = world, seed, tuple(teams), perturb
        self._ids = {spec.name: spec.block_id for spec in world.block_specs}
        self.frames = 0
        self._period_ns = int(round(1e9 / self.fps)) if self.fps > 0 else 0
        self._next_ns = 0
        self._arms: dict[str, tuple[tuple[float, ...], float]] = {
            t: (tuple(world.panda.q_neutral), world.panda.gripper.width_max) for t in self.teams}
        self._lock = threading.Lock()
        self._queue: queue.SimpleQueue[SceneState | None] = queue.SimpleQueue()
        self._subs: list[Any] = []
        self._thread: threading.Thread | None = None
        self.error = ""

    def attach(self, node: Node) -> None:
        """Subscribe to the truth and each arm's state on ``node`` and start drawing."""
        for t in self.teams:
            self._subs.append(node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, functools.partial(self._on_joints, t),
                                             arm=t))
            self._subs.append(node.subscribe(keys.GRIPPER_STATE, robot_pb2.GripperState,
                                             functools.partial(self._on_gripper, t), arm=t))
        self._subs.append(node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, self._on_truth))
        self._thread = threading.Thread(target=self._draw, name="scene-video", daemon=True)
        self._thread.start()

    def _on_joints(self, team: str, m: robot_pb2.JointState) -> None:
        if len(m.position) == 7:
            with self._lock:
                self._arms[team] = (tuple(m.position), self._arms[team][1])

    def _on_gripper(self, team: str, m: robot_pb2.GripperState) -> None:
        with self._lock:
            self._arms[team] = (self._arms[team][0], float(m.width))

    def _on_truth(self, m: sim_pb2.SimTruth) -> None:
        stamp = int(m.header.stamp_ns)
        if self._period_ns <= 0 or stamp < self._next_ns:
            return
        self._next_ns = (stamp // self._period_ns + 1) * self._period_ns
        with self._lock:
            arms = dict(self._arms)
        self._queue.put(scene_state(self._ids, m, arms))

    def _draw(self) -> None:
        writer: Any = None
        cell: SimCell | None = None
        try:
            cell = SimCell(self.world, self.seed, self.teams, camera=False, perturb=self.perturb)
            while True:
                st = self._queue.get()
                if st is None:
                    return
                cell.pose_scene(st.blocks, st.turntable_rad, st.arms)
                rgb = cell.render_overview()
                if writer is None:
                    self.path.parent.mkdir(parents=True, exist_ok=True)
                    h, w = rgb.shape[:2]
                    writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter.fourcc(*"mp4v"), self.fps, (w, h))
                writer.write(cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2BGR))
                self.frames += 1
        except Exception as exc:  # a video must never take the match down: say so, keep watching
            self.error = repr(exc)
            _log.error("video failed", extra=kv(path=str(self.path), error=self.error))
        finally:
            if writer is not None:
                writer.release()
            if cell is not None:
                cell.close()

    def close(self) -> None:
        """Stop taking states, draw the ones queued, and finish the file."""
        for s in self._subs:
            s.undeclare()
        self._subs.clear()
        self._queue.put(None)
        if self._thread is not None:
            self._thread.join()
