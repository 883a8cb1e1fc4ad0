"""The bus's key table without a bus: keys read back into their parts (cell, service, path, arm).
The typed bus between real processes: tests/bus/test_bus.py."""

from __future__ import annotations

from pickbus.bus import keys


def test_keys_read_back_into_their_parts() -> None:
    k = keys.JOINT_STATE.expr("c1", arm="blue")
    p = keys.split_key(k)
    assert p == keys.KeyParts("c1", "robot", "blue/joint_state") and p.rel == "robot/blue/joint_state"
    assert p.arm == "blue" and keys.split_key(keys.CLOCK.expr("c1")) == keys.KeyParts("c1", "clock", "")
    assert keys.in_cell(k, "c2") == keys.JOINT_STATE.expr("c2", arm="blue")
    assert keys.split_key("foxglove/tf/x") is None and keys.in_cell("foxglove/tf/x", "c2") == "foxglove/tf/x"
    assert keys.split_key(keys.SCORE.expr("c1")).arm == ""  # type: ignore[union-attr]
