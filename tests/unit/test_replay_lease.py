"""Which recorded keys get the player's lease (:mod:`services.recorder.play_lease`): the
arm's command keys, whose types carry ``lease``, and nothing else. A recorded match replayed onto
live bridges: tests/system/test_replay_lease.py."""

from __future__ import annotations

from pickbus.bus import keys
from pickbus.v1 import robot_pb2 as R


def test_the_player_relays_its_lease_on_every_arm_command_key_and_nothing_else() -> None:
    """Which recorded keys get the player's lease: the arm's command keys (their types carry ``lease``)."""
    from services.recorder.play_lease import command_arm

    for row, cls in ((keys.JOINT_TARGET, R.JointTarget), (keys.JOINT_TRAJECTORY, R.JointTrajectory),
                     (keys.JOINT_STREAM, R.JointStreamTarget), (keys.STOP, R.StopCommand),
                     (keys.GRIPPER_COMMAND, R.GripperCommand), (keys.RECOVER, R.RecoverCommand)):
        assert command_arm(row.expr("c1", arm="red"), cls.DESCRIPTOR.full_name) == "red", row
    assert command_arm(keys.JOINT_STATE.expr("c1", arm="blue"), R.JointState.DESCRIPTOR.full_name) == ""
    assert command_arm("pickbus/c1/strategy/blue/state", "pickbus.v1.StrategyState") == ""
