"""The arm's exclusive lease (bridge/lease.py, pickbus.client.lease), plain and under ``secure``.

Real router, real sim process, real clients: a holder's commands run, anyone else's are refused
NOT_LEASE_HOLDER with the holder named (a stop is accepted from anyone), a deliberate takeover is
seen by the old holder, the lease goes with its holder's liveliness token, a heartbeating lease
whose heartbeats stop is released and its motion braked while the holder's token stays (the sim
DEGRADED naming it until it acquires again), ``pickbus send`` fails naming the holder, a reserved
lease (``--lease``) is only for its service, and a lease from before
a bridge restart is refused saying so and acquired again.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.node import Node, Subscriber
from pickbus.client import Arm, LeaseError, lease_for
from pickbus.client.lease import Lease
from pickbus.testing.procs import Proc, start_proc
from pickbus.testing.security import TestBus
from pickbus.v1 import common_pb2, robot_pb2 as R

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

ARM = "blue"


class Stack:
    def __init__(self, tb: TestBus, sim: Proc) -> None:
        self.tb = tb
        self.sim = sim


@pytest.fixture(scope="module", params=["plain", "secure"])
def stack(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Stack]:
    secure = request.param == "secure"
    tb = TestBus(tmp_path_factory.mktemp(f"lease-{request.param}"), cell=f"lease{request.param}", secure=secure)
    sim = start_proc("sim-lease", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "1",
                                   "--teams", ARM], env=tb.env())
    try:
        with Node("tests", tb.config("tests")) as probe:
            probe.subscribe(keys.JOINT_STATE, R.JointState, arm=ARM).recv(timeout_s=90.0)
        yield Stack(tb, sim)
    finally:
        sim.stop()
        tb.close()


def _result(sub: "Subscriber[R.CommandResult]", cid: int, timeout_s: float = 20.0) -> R.CommandResult:
    deadline = time.monotonic() + timeout_s
    while True:
        r = sub.recv(timeout_s=max(0.01, deadline - time.monotonic()))
        if r.command_id == cid:
            return r


def _wait_state(sub: "Subscriber[R.LeaseState]", pred: "type[object] | object", timeout_s: float = 20.0) -> R.LeaseState:
    return sub.wait_latest(timeout_s, pred)  # type: ignore[arg-type]


def test_only_the_holder_commands_the_arm_and_a_takeover_is_seen(stack: Stack) -> None:
    tb = stack.tb
    with Node("ctl-a", tb.config("tests")) as a, Node("cli-send", tb.config("operator")) as b:
        seen = b.subscribe(keys.LEASE_STATE, R.LeaseState, queue_size=16, arm=ARM)
        arm_a = Arm(a, ARM)
        lid = arm_a.lease.acquire()
        assert lid
        _wait_state(seen, lambda s: s.holder == "ctl-a")
        q0 = arm_a.state().q
        arm_a.move_to_joints(q0 + np.array([0.1, 0, 0, 0, 0, 0, 0]), timeout_s=30.0)   # the holder's motion runs

        # another authorised client: cannot acquire, its commands are refused, its stop is accepted
        lease_b = lease_for(b, ARM)
        with pytest.raises(LeaseError) as e:
            lease_b.acquire()
        assert e.value.code == "NOT_LEASE_HOLDER" and "ctl-a" in e.value.message
        res = b.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=64, arm=ARM)
        time.sleep(0.5)
        b.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM).put(
            R.JointTarget(command_id=7001, position=list(q0)))
        r = _result(res, 7001)
        assert not r.accepted and r.code == R.NOT_LEASE_HOLDER and "ctl-a" in r.message
        b.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM).put(
            R.JointTarget(command_id=7002, position=list(q0), lease="forged"))
        r = _result(res, 7002)
        assert not r.accepted and r.code == R.NOT_LEASE_HOLDER
        b.publisher(keys.GRIPPER_COMMAND, R.GripperCommand, arm=ARM).put(
            R.GripperCommand(command_id=7003, mode=R.GripperCommand.MOVE, width=0.05, speed=0.1))
        r = _result(res, 7003)
        assert not r.accepted and r.code == R.NOT_LEASE_HOLDER
        b.publisher(keys.STOP, R.StopCommand, arm=ARM).put(R.StopCommand(command_id=7004))
        assert _result(res, 7004).accepted, "a stop is accepted from anyone (safety first)"

        # a deliberate takeover: the old holder sees it and its next motion is refused
        lease_b.acquire(takeover=True)
        st = _wait_state(seen, lambda s: s.holder == "cli-send")
        assert "takeover by cli-send" in st.reason and st.previous_holder == "ctl-a" and st.takeovers >= 1
        deadline = time.monotonic() + 10.0
        while arm_a.lease.id and time.monotonic() < deadline:
            time.sleep(0.05)
        assert arm_a.lease.id == "" and "takeover by cli-send" in arm_a.lease.lost_reason
        with pytest.raises(LeaseError) as e:
            arm_a.move_to_joints(q0, timeout_s=10.0)
        assert "cli-send" in e.value.message

        # released: the arm is free and the first holder takes it again; its token going frees it
        lease_b.release()
        _wait_state(seen, lambda s: s.holder == "" and "released" in s.reason)
        arm_a.move_to_joints(q0, timeout_s=30.0)   # acquires again on the first motion
        assert arm_a.lease.id
    st = _watch_free(tb)
    assert "ctl-a gone" in st.reason


HEARTBEAT_MS = 200  #: generous: a loaded machine may hold a thread for tens of ms


def test_a_lease_whose_heartbeats_stop_is_released_and_its_motion_braked(stack: Stack) -> None:
    tb = stack.tb
    with Node("ctl-hb", tb.config("tests")) as a:
        seen = a.subscribe(keys.LEASE_STATE, R.LeaseState, queue_size=16, arm=ARM)
        motion = a.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=256, arm=ARM)
        status = a.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, queue_size=16, service="sim")
        lease = Lease(a, ARM, heartbeat_ms=HEARTBEAT_MS)
        lid = lease.acquire()
        q0 = Arm(a, ARM).state().q
        time.sleep(10 * HEARTBEAT_MS / 1e3)   # ten periods: the heartbeats keep it
        assert lease.query().holder == "ctl-hb" and lease.id == lid
        # a slow motion under the lease, then the heartbeats stop (the node and its token stay)
        a.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM).put(
            R.JointTarget(command_id=7101, position=list(q0 + np.array([0.6, 0, 0, 0, 0, 0, 0])), velocity_scale=0.05,
                          lease=lid))
        motion.wait_latest(20.0, lambda m: m.command_id == 7101 and m.phase == R.MotionState.MOVING)
        lease.close()
        st = _wait_state(seen, lambda s: s.holder == "" and "no heartbeat" in s.reason)
        assert "ctl-hb" in st.reason, st
        motion.wait_latest(20.0, lambda m: m.phase == R.MotionState.STOPPED)
        deg = status.wait_latest(20.0, lambda m: m.state == common_pb2.ServiceStatus.DEGRADED)
        assert "ctl-hb" in deg.state_reason and "heartbeat" in deg.state_reason, deg.state_reason
        arm_status = a.subscribe(keys.ROBOT_STATUS, common_pb2.ServiceStatus, queue_size=4, arm=ARM)
        counted = arm_status.wait_latest(20.0, lambda m: any(c.name == "lease_heartbeat_lost" for c in m.counters))
        assert dict((c.name, c.value) for c in counted.counters)["lease_heartbeat_lost"] >= 1
        # its next command is refused; acquiring again (without a heartbeat) clears the DEGRADED state
        res = a.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=64, arm=ARM)
        a.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM).put(
            R.JointTarget(command_id=7102, position=list(q0), lease=lid))
        r = _result(res, 7102)
        assert not r.accepted and r.code == R.NOT_LEASE_HOLDER
        Lease(a, ARM, heartbeat_ms=0).acquire()
        status.wait_latest(20.0, lambda m: m.state == common_pb2.ServiceStatus.RUNNING)


def _watch_free(tb: TestBus) -> R.LeaseState:
    with Node("tests", tb.config("tests"), liveliness=False) as w:
        seen = w.subscribe(keys.LEASE_STATE, R.LeaseState, queue_size=4, arm=ARM)
        return seen.wait_latest(20.0, lambda s: s.holder == "")


def _send(tb: TestBus, what: str, *values: str) -> tuple[int, list[dict[str, object]]]:
    p = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "send", what, "--arm", ARM, "--timeout", "20",
                        *values], env=tb.env(), capture_output=True, text=True, timeout=120)
    lines = [json.loads(ln) for ln in p.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        lines = [{"error": p.stderr[-2000:]}]
    return p.returncode, lines


def test_pickbus_send_asks_for_the_lease_and_names_the_holder(stack: Stack) -> None:
    tb = stack.tb
    with Node("strategy-blue", tb.config("strategy-blue")) as holder:
        arm = Arm(holder, ARM)
        arm.lease.acquire()
        q = [f"{v:.6f}" for v in arm.state().q]   # argparse takes -2.5e-06 for an option
        code, out = _send(tb, "joints", *q)
        assert code == 3, out
        assert "strategy-blue" in str(out[-1]["error"]) and out[-1]["code"] == "NOT_LEASE_HOLDER"
        code, out = _send(tb, "stop")
        assert code == 0, out     # a stop needs no lease
        arm.lease.release()
        code, out = _send(tb, "joints", "--wait", *q)
        assert code == 0, out
    st = _watch_free(tb)
    assert st.holder == ""


def test_a_reserved_lease_is_only_for_its_service(tmp_path: Path) -> None:
    """``--lease ctl-{arm}``: only ctl-blue may acquire; others are refused naming the reservation."""
    with TestBus(tmp_path, cell="leasereserved", secure=False) as tb:
        sim = start_proc("sim-reserved", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed",
                                          "1", "--teams", ARM, "--lease", "ctl-{arm}"], env=tb.env())
        try:
            with Node("other", tb.config()) as other, Node(f"ctl-{ARM}", tb.config()) as ctl:
                other.subscribe(keys.JOINT_STATE, R.JointState, arm=ARM).recv(timeout_s=90.0)
                with pytest.raises(LeaseError) as e:
                    lease_for(other, ARM).acquire(takeover=True)
                assert e.value.code == "NOT_LEASE_HOLDER" and "reserved for ctl-blue" in e.value.message
                assert lease_for(ctl, ARM).acquire()
        finally:
            assert sim.stop() == 0


def test_a_lease_from_before_a_bridge_restart_is_refused_and_acquired_again(tmp_path: Path) -> None:
    """The bridge restarts while a client holds the lease: a command carrying the old id is refused
    NOT_LEASE_HOLDER saying the bridge restarted (not accepted, not unanswered), the client drops the
    id on its own (the new bridge's free lease_state, confirmed by a query) and its next motion
    acquires a new lease and runs."""
    argv = [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "1", "--teams", ARM]
    with TestBus(tmp_path, cell="leaserestart", secure=False) as tb:
        sim = start_proc("sim-restart-1", argv, env=tb.env())
        try:
            with Node("ctl-restart", tb.config()) as node:
                arm = Arm(node, ARM)
                q0 = arm.state(timeout_s=90.0).q
                old = arm.lease.acquire()
                arm.move_to_joints(q0 + np.array([0.05, 0, 0, 0, 0, 0, 0]), timeout_s=30.0)
                assert sim.stop() == 0
                sim = start_proc("sim-restart-2", argv, env=tb.env())
                res = node.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=64, arm=ARM)
                status = node.subscribe(keys.ROBOT_STATUS, common_pb2.ServiceStatus, queue_size=1, arm=ARM)
                status.recv(timeout_s=90.0)   # the new bridge runs
                pub = node.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM)
                time.sleep(0.5)
                pub.put(R.JointTarget(command_id=9101, position=list(q0), lease=old))
                r = _result(res, 9101)
                assert not r.accepted and r.code == R.NOT_LEASE_HOLDER, r
                assert "restarted" in r.message and "acquire it again" in r.message, r.message
                deadline = time.monotonic() + 30.0
                while arm.lease.id == old and time.monotonic() < deadline:
                    time.sleep(0.05)
                assert arm.lease.id == "" and "no longer has this lease" in arm.lease.lost_reason
                arm.move_to_joints(q0, timeout_s=30.0)   # acquires a new lease on the way
                assert arm.lease.id and arm.lease.id != old
        finally:
            assert sim.stop() == 0
