"""Referee scoring rules: value x altitude for blocks on the goal platform or on blocks on it."""

from __future__ import annotations

import numpy as np
import pytest

from pickbus.services.referee.scoring import BlockPose, score_stack

EDGE = 0.0508
TOP = 0.2
GOAL = np.array([0.562, 0.821, TOP])


def _T(x: float, y: float, z: float, yaw: float = 0.0, tilt: float = 0.0) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    ct, st = np.cos(tilt), np.sin(tilt)
    Rx = np.array([[1, 0, 0], [0, ct, -st], [0, st, ct]])
    T = np.eye(4)
    T[:3, :3] = Rz @ Rx
    T[:3, 3] = [x, y, z]
    return T


def test_stack_of_three_scores_value_times_altitude() -> None:
    blocks = [BlockPose(f"b{i}", 10 if i < 2 else 20, _T(GOAL[0] + 0.003 * i, GOAL[1], TOP + EDGE / 2 + i * EDGE, yaw=0.3 * i))
              for i in range(3)]
    stack = score_stack(blocks, GOAL, (0.25, 0.25), EDGE)
    assert [s.block_id for s in stack] == ["b0", "b1", "b2"]
    want = 10 * 25.4 + 10 * 76.2 + 20 * 127.0
    assert sum(s.points for s in stack) == pytest.approx(want, rel=1e-6)


def test_blocks_not_resting_on_the_stack_do_not_count() -> None:
    blocks = [
        BlockPose("base", 10, _T(GOAL[0], GOAL[1], TOP + EDGE / 2)),
        BlockPose("floating", 20, _T(GOAL[0], GOAL[1], TOP + EDGE / 2 + EDGE + 0.05)),   # held above the stack
        BlockPose("beside", 10, _T(GOAL[0] + 0.3, GOAL[1], TOP + EDGE / 2)),              # off the platform
        BlockPose("floor", 10, _T(GOAL[0], GOAL[1] + 0.2, EDGE / 2)),                     # fell to the floor
        BlockPose("tilted_on_base", 20, _T(GOAL[0], GOAL[1], TOP + EDGE + EDGE * np.sqrt(2) / 2, tilt=np.pi / 4)),
    ]
    names = {s.block_id for s in score_stack(blocks, GOAL, (0.25, 0.25), EDGE)}
    assert names == {"base", "tilted_on_base"}
