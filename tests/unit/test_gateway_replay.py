"""The gateway's pieces that need no robot: the replay's realignment points, its what-would-happen
check, real-time scheduling that falls back quietly, and the rt_priority setting."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from bridge.real.config import ConfigError, load_config, spec_for
from pickbus.sched import raise_priority
from pickbus.testing.replay import Recording, split_points, would
from pickbus.v1 import robot_pb2
from pickbus.world.config import load_world

R = robot_pb2


def _rec(kinds: list[str]) -> Recording:
    cls = {"joint_target": R.JointTarget, "joint_trajectory": R.JointTrajectory, "stop": R.StopCommand,
           "gripper_command": R.GripperCommand}
    commands, messages = [], {}
    for i, k in enumerate(kinds):
        msg = cls[k](command_id=i + 1)
        key = (msg.DESCRIPTOR.full_name, i + 1)
        commands.append((1000 * (i + 1), k, key))
        messages[key] = msg
    return Recording(commands, messages, {}, {}, {}, np.zeros(7), 1.0)


def test_split_points_are_the_motions_after_a_stop() -> None:
    """A motion after a recorded stop or a guard's stop (gripper commands in between do not count)
    starts where the world left the sim's arm: the replay realigns there and only there."""
    rec = _rec(["joint_target", "joint_trajectory", "stop", "gripper_command", "joint_trajectory",
                "joint_target", "stop", "joint_target", "gripper_command"])
    assert [c[1] for _, _, c in split_points(rec)] == [5, 8]
    assert split_points(_rec(["joint_target", "gripper_command", "joint_trajectory"])) == []
    guarded = _rec(["joint_target", "joint_trajectory", "gripper_command", "joint_target", "joint_trajectory"])
    guarded.sim_guard_stopped = {2}   # the sim's bridge braked motion 2 on contact (no stop command recorded)
    assert [c[1] for _, _, c in split_points(guarded)] == [4]


def test_would_says_why_a_trajectory_from_elsewhere_is_refused() -> None:
    """The realignment note says what the gateway would have answered from where its arm was."""
    spec = spec_for(load_config(None, model="fr3"), load_world())
    q = (spec.lower + spec.upper) / 2
    traj = R.JointTrajectory(command_id=1)
    for i in range(1, 11):
        traj.points.add(position=list(q + np.array([0, 0, 0, 0, 0, 0.001 * i, 0])), time_from_start_s=0.02 * i)
    assert would(spec, traj, q) == ""
    why = would(spec, traj, q + np.array([0, 0, 0, 0, 0, -0.03, 0]))
    assert why.startswith("ACCELERATION_LIMIT") and "joint 6" in why


def test_raise_priority_never_raises_and_says_what_it_got() -> None:
    """SCHED_FIFO where permitted, else nice or the default: the gateway runs either way."""
    got: list[str] = []
    t = threading.Thread(target=lambda: got.append(raise_priority(10)))   # a thread: not this test's main one
    t.start()
    t.join()
    assert got and got[0].split()[0] in ("SCHED_FIFO", "nice", "default")
    assert raise_priority(0) == "default (not asked)"


def test_rt_priority_is_checked() -> None:
    assert load_config(None, rt_priority=0).rt_priority == 0
    assert load_config(None).rt_priority == 80
    with pytest.raises(ConfigError):
        load_config(None, rt_priority=120)
