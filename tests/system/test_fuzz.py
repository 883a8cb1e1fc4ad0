"""Bad input on a real cell: property-based fuzzing of every key a service subscribes to and every
queryable, then oversized and flooding commands.

One cell (router, sim, kinematics, gripper, each arm's perception and strategy (blue and red), referee,
recorder, view, each its own process on a private router: :class:`pickbus.testing.fuzz.FuzzCell`).
Hypothesis runs on fixed seeds (``derandomize`` for the @given test), so CI sends the same inputs
every time. The test sends a small budget in two rounds (a check after each); ``pickbus bench fuzz``
sends 10,000 inputs:

- every target of the key table gets random bytes, truncated and wrong-type messages, bad
  encodings, NaN / inf / huge / out-of-limit values and out-of-order / duplicate sequence
  numbers: no service dies, loses its token or even catches an exception; every query is answered
  (bad ones with their code); every reject is in the consumer's ServiceStatus counters; the
  bridge's joint state and reference never leave the limits;
- a joint target of any shape is answered exactly as ``bridge/limits.py`` says;
- a million-point trajectory and a 100 MB payload are refused TOO_LARGE with a reason (Zenoh's
  default max message size is 1 GiB, so 100 MB reaches the bridge), 10,000 targets in a second
  are all answered (accepted, or PREEMPTED when dropped from the full inbox), the bridge stays up
  with a bounded peak RSS (printed) and the arm inside its limits.

(The id of a command read from its raw bytes, fuzzed in process: tests/unit/test_fuzz.py.)
"""

from __future__ import annotations

import math
import time
from typing import Iterator

import pytest
from hypothesis import HealthCheck, given, settings

from bridge import limits
from bridge.sim.robot import spec_from_world
from pickbus.bus import keys
from pickbus.testing.fuzz import FuzzCell, Results, SafetyMonitor, targets
from pickbus.testing.fuzz_run import run_fuzz
from pickbus.testing.fuzz_payloads import joint_values
from pickbus.testing.fuzz_stress import flood, huge_trajectory, take_lease
from pickbus.v1 import robot_pb2
from pickbus.world.config import load_world

WORLD = load_world()
SPEC = spec_from_world(WORLD, WORLD.sim.timestep)


@pytest.fixture(scope="module")
def cell() -> Iterator[FuzzCell]:
    c = FuzzCell()
    try:
        yield c
    finally:
        c.close()


def test_every_input_is_fuzzed_and_no_service_crashes(cell: FuzzCell) -> None:
    rep = run_fuzz(cell, inputs=500, batch=3, seed=0)
    logs = f"logs in {cell.log_dir}"
    print(f"fuzz: {rep.inputs} inputs, {rep.crashes} crashes, bridge peak RSS {rep.bridge_peak_rss_mb} MB, "
          f"{rep.wall_s} s, checks {rep.checkpoints}")
    assert rep.crashes == 0, (rep.crashed, logs)
    assert all(cell.alive().values()), (cell.alive(), logs)
    assert len(rep.checkpoints) >= 2 and all(c["crashed"] == 0 for c in rep.checkpoints), rep.checkpoints
    rows = {t.name for t in targets(cell.cell, cell.arms, cell.players)}
    assert {"joint_target/blue", "joint_target/red", "camera_image/red", "predict/red"} <= rows, rows
    assert set(rep.per_target) == rows, f"not fuzzed: {rows - set(rep.per_target)}"
    assert set(rep.per_kind) == {"random", "truncated", "wrong_type", "bad_encoding", "values", "sequence"}
    assert rep.unanswered == [], rep.unanswered
    assert rep.uncounted == [], (rep.uncounted, rep.expected, rep.counted)
    assert rep.ok_on_non_finite == [], rep.ok_on_non_finite
    assert rep.limit_violations == [] and rep.joint_states > 100, rep.limit_violations
    # the rejects are really there: every consumer counted some, the bridge refused commands by code
    for svc in ("sim", "kinematics", "gripper", "perception-blue", "strategy-blue", "perception-red", "strategy-red",
                "referee"):
        assert sum(rep.counted[svc].get(c, 0) for c in ("decode_error", "wrong_type", "bad_encoding")) > 0, svc
    refusals = {code for row in ("joint_target", "joint_trajectory", "joint_stream", "gripper_command")
                for arm in cell.arms for code in rep.rejects.get(f"{row}/{arm}", {})}
    assert refusals & {"POSITION_LIMIT", "WRONG_DOF", "NOT_FINITE", "VELOCITY_LIMIT", "GRIPPER_RANGE"}, refusals


def test_a_joint_target_of_any_shape_is_answered_as_the_limits_say(cell: FuzzCell) -> None:
    assert cell.node is not None
    lease = take_lease(cell)
    results = Results(cell.node, cell.arm)
    safety = SafetyMonitor(cell.node, cell.arm, cell.model)
    pub = cell.node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=cell.arm)
    ids = iter(range(55_000_000, 56_000_000))
    try:
        @settings(max_examples=40, derandomize=True, database=None, deadline=None,
                  suppress_health_check=list(HealthCheck))
        @given(q=joint_values(cell.model), scale=joint_values(cell.model).map(lambda v: v[0] if v else 0.5))
        def check(q: list[float], scale: float) -> None:
            for _ in range(3):  # the cell's own strategy may brake the arm (a stop is taken from anyone)
                cid = next(ids)
                msg = robot_pb2.JointTarget(command_id=cid, position=q, velocity_scale=scale, lease=lease)
                want, _ = limits.check_target(SPEC, msg)
                pub.put(msg)
                end = time.monotonic() + 20.0
                while not results.get(cid):
                    assert time.monotonic() < end, f"no answer to {msg}"
                    time.sleep(0.01)
                got = results.get(cid)[0]
                if not (got.code == robot_pb2.PREEMPTED and "stop received after" in got.message):
                    break   # a target the stop overtook is sent again, with a new id
            assert got.code == want.code, (q, scale, robot_pb2.RefusalCode.Name(got.code), want)
            assert got.accepted == want.ok and (got.accepted or got.message), got

        check()
        time.sleep(1.0)
        assert safety.violations == [] and safety.samples > 0, safety.violations
    finally:
        safety.close()
        results.close()
        pub.undeclare()


@pytest.mark.realtime  # 10,000 targets paced in wall time at a realtime sim: alone, not beside another worker
def test_oversized_and_flooding_commands_are_refused_with_a_reason(cell: FuzzCell) -> None:
    lease = take_lease(cell)
    big = huge_trajectory(cell, points=1_000_000, lease=lease, command_id=77_000_001)
    huge = huge_trajectory(cell, payload_mb=100.0, lease=lease, command_id=77_000_002)
    many = flood(cell, n=10_000, within_s=1.0, lease=lease)
    for r in (big, huge, many):
        print(f"{r.name}: {r.payload_mb} MB x {r.sent}: {r.answers}, bridge peak RSS {r.rss_before_mb} -> "
              f"{r.rss_after_mb} MB, {r.wall_s} s")
        assert r.alive and cell.alive()["sim"], (r, cell.log_dir)
        assert r.violations == [], r.violations
        assert r.rss_after_mb < 2048, r  # bounded: the bridge never keeps what it refused
    assert big.answers == {"TOO_LARGE": 1} and "10000" in big.messages[0], big
    # Zenoh's default max message size is 1 GiB: 100 MB reaches the bridge, which refuses it by size
    assert huge.delivered and huge.answers == {"TOO_LARGE": 1}, huge
    assert many.unanswered == 0 and set(many.answers) <= {"accepted", "PREEMPTED"}, many
    # the counters' window holds the commands of others too (the strategy whose lease was taken over):
    # every command received is the flood's or answered to someone else, every drop answered PREEMPTED
    # but a dropped stop (another client's brake during the flood), answered accepted: its brake went
    # straight to the loop (seen once: 6,520 drops, 6,519 PREEMPTED)
    others = many.counters.get("received", 0) - many.sent
    assert 0 <= others <= sum(many.other_answers.values()), many
    preempted = many.answers.get("PREEMPTED", 0) + many.other_answers.get("PREEMPTED", 0)
    dropped_stops = many.counters.get("dropped_stops", 0)
    assert dropped_stops <= many.other_answers.get("accepted", 0), many
    assert preempted >= many.counters.get("dropped", 0) - dropped_stops > 0, many
    # after all that the arm still takes a plain command
    q = [0.1, -0.6, 0.0, -2.2, 0.0, 1.6, 0.8]
    after = _answer(cell, robot_pb2.JointTarget(command_id=77_100_000, position=q, lease=lease))
    assert after.accepted, after
    assert all(math.isfinite(x) for x in q)


def _answer(cell: FuzzCell, msg: robot_pb2.JointTarget) -> robot_pb2.CommandResult:
    assert cell.node is not None
    results = Results(cell.node, cell.arm)
    pub = cell.node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=cell.arm)
    try:
        pub.put(msg)
        end = time.monotonic() + 20.0
        while not results.get(msg.command_id):
            assert time.monotonic() < end, "no answer"
            time.sleep(0.02)
        return results.get(msg.command_id)[0]
    finally:
        pub.undeclare()
        results.close()
