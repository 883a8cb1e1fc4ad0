"""Referee scoring rules on given poses: value x altitude for blocks on the goal platform or on
blocks on it; blocks not resting on the stack do not count; only released blocks count. The
referee as a process on the bus and on real physics: tests/bus/test_referee.py."""

from __future__ import annotations

import numpy as np
import pytest

from services.referee.scoring import BlockPose, score_stack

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


# -- only released blocks count --------------------------------------------------------------------


def test_released_only_excludes_a_block_touching_a_robot() -> None:
    from services.referee.scoring import released_only

    blocks = [BlockPose(f"b{i}", 10, _T(GOAL[0], GOAL[1], TOP + EDGE / 2 + i * EDGE)) for i in range(3)]
    stack = score_stack(blocks, GOAL, (0.25, 0.25), EDGE)
    counted, excluded = released_only(stack, {"b2": ["blue/left_finger", "blue/right_finger"], "b0": []})
    assert [s.block_id for s in counted] == ["b0", "b1"]
    assert [x.block_id for x in excluded] == ["b2"]
    assert "blue/left_finger" in excluded[0].reason and excluded[0].altitude_mm == pytest.approx(127.0, abs=0.1)
