"""Fuzzed in process (no cell): every command type, of any content the fuzzer makes, has its
``command_id`` read back from its raw bytes (:func:`bridge.limits.command_id_of`), so the
bridge answers a payload it will not decode under its own id. Hypothesis on fixed seeds
(``derandomize``). Bad input on a real cell: tests/system/test_fuzz.py."""

from __future__ import annotations

from google.protobuf.message import Message
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bridge import limits
from pickbus.testing.fuzz_payloads import message_strategy
from pickbus.v1 import robot_pb2


@settings(max_examples=200, derandomize=True, database=None, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.sampled_from([robot_pb2.JointTarget, robot_pb2.JointTrajectory, robot_pb2.JointStreamTarget,
                        robot_pb2.StopCommand, robot_pb2.GripperCommand, robot_pb2.RecoverCommand]).flatmap(
    lambda cls: message_strategy(cls, depth=2)))
def test_an_oversized_command_is_answered_under_its_own_id(msg: Message) -> None:
    """The bridge answers a payload it will not decode with the id read from the raw bytes."""
    assert limits.command_id_of(msg.SerializeToString()) == getattr(msg, "command_id")
