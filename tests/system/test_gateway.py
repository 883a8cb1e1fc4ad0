"""The libfranka gateway against franky-sim, a peer that speaks Franka's real network protocol.

franky-sim 1.0.4 (robot on TCP 1337, gripper on 1338, state over UDP; its own FR3 + hand in MuJoCo)
runs from its own venv (``make franky-sim``, under ``$PICKBUS_CACHE``) on 127.0.0.1; `pickbus
gateway --model fr3` connects to it with pylibfranka, and this test drives the arm over the bus
with the same client as the sim-bridge tests. franky-sim's clock is its own simulation (slower than
wall time on a loaded machine), so waits are generous; positions are compared with what the peer
itself reports. Skipped only when the venv is missing (``make test`` installs it). The gateway's
configuration, no robot: tests/unit/test_gateway.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from typing import Iterator

import numpy as np
import pytest

from bridge.real.config import FR3_LIMITS
from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.client import Arm
from pickbus.testing.arm_client import ArmClient
from pickbus.testing.franky import FRANKY_SIM, start_franky_sim
from pickbus.testing.procs import Proc, proc_env, start_proc
from pickbus.v1 import common_pb2, robot_pb2

pytestmark = pytest.mark.realtime  #: against a wall-clock peer: one at a time (`make test`'s second pass)
R = robot_pb2
ARM = "blue"
LOWER = np.asarray(FR3_LIMITS["joint_lower"])
UPPER = np.asarray(FR3_LIMITS["joint_upper"])


@pytest.fixture(scope="module")
def franky() -> Iterator[Proc]:
    if not FRANKY_SIM.exists():
        pytest.skip(f"franky-sim not installed at {FRANKY_SIM} (make franky-sim)")
    proc = start_franky_sim()
    yield proc
    proc.stop()


@pytest.fixture(scope="module")
def gateway(router: str, franky: Proc) -> Iterator[tuple[BusConfig, Proc]]:
    bus = BusConfig(cell="gwtest", connect=(router,))
    proc = start_proc("gateway", [sys.executable, "-m", "pickbus.cli.main", "gateway", "--robot-ip", "127.0.0.1",
                                  "--model", "fr3", "--realtime-ignore", "--arm", ARM, "--lease", "ctl-{arm}"],
                      env=proc_env(bus))
    with Node("probe", bus) as probe:
        st = probe.subscribe(keys.ROBOT_STATUS, common_pb2.ServiceStatus, arm=ARM)
        try:
            st.wait_latest(60.0, lambda m: m.phase == "running")
        except Exception:
            proc.stop()
            raise AssertionError("gateway did not reach running:\n" + proc.log()[-3000:])
    yield bus, proc
    rc = proc.stop()
    assert rc == 0, "gateway did not shut down cleanly on SIGTERM:\n" + proc.log()[-3000:]


@pytest.fixture(scope="module")
def client(gateway: tuple[BusConfig, Proc]) -> Iterator[ArmClient]:
    with Node("test-client", gateway[0]) as node:
        cl = ArmClient(node, ARM, truth=False)
        time.sleep(0.5)
        yield cl


def test_connects_and_publishes_the_peers_state(client: ArmClient, gateway: tuple[BusConfig, Proc]) -> None:
    js = client.js.wait_latest(10.0)
    assert list(js.name) == [f"fr3_joint{i}" for i in range(1, 8)]
    q = np.asarray(js.position)
    assert q.shape == (7,) and np.all(q >= LOWER) and np.all(q <= UPPER)
    assert len(js.effort_ext) == 7, "external torques (tau_ext_hat_filtered) are published"
    assert abs(js.header.stamp_ns - time.time_ns()) < 5e9, "stamps are on the bus clock (wall time here)"
    st = client.status.wait_latest(5.0)
    assert st.bridge_kind == "real" and st.state == common_pb2.ServiceStatus.RUNNING
    with Node("status-reader", gateway[0]) as node:
        svc = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service="gateway")
        s = svc.wait_latest(10.0)
        assert s.bridge_kind == "real" and s.phase == "running"
    assert "idle -> running" in gateway[1].log() and "connecting -> idle (connected" in gateway[1].log()
    assert "own process" in gateway[1].log(), "the 1 kHz loop runs in its own process (--control process)"


def test_moves_to_two_configurations(client: ArmClient) -> None:
    q0 = client.q()
    for dq in (np.array([0.3, -0.2, 0.2, 0.3, -0.2, 0.3, 0.3]), np.array([-0.2, 0.2, -0.1, -0.2, 0.2, -0.2, -0.3])):
        goal = np.clip(q0 + dq, LOWER + 0.05, UPPER - 0.05)
        js = client.move(goal, timeout_s=120.0)
        assert np.max(np.abs(np.asarray(js.position) - goal)) < 5e-3, "arrived where the peer itself says it is"


def test_follows_a_trajectory_with_the_tracking_error_measured(client: ArmClient) -> None:
    q0 = client.q()
    traj = R.JointTrajectory(command_id=client.new_id())
    n = 200
    for i in range(n + 1):  # a cosine swing of joint 1 and 4 over 2 s
        ramp = 0.5 * (1.0 - np.cos(np.pi * i / n))
        traj.points.add(position=list(q0 + np.array([0.4, 0, 0, 0.3, 0, 0, 0]) * ramp), time_from_start_s=2.0 * i / n)
    client.pub_traj.put(traj)
    assert client.result(traj.command_id).accepted
    errors = []
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        js = client.js.recv(timeout_s=5.0)
        errors.append(np.max(np.abs(np.asarray(js.position) - np.asarray(js.position_cmd))))
        m = client.ms.wait_latest(5.0)
        if m.command_id == traj.command_id and m.phase == R.MotionState.ARRIVED:
            break
    err = np.asarray(errors)
    print(f"tracking error over {len(err)} states: rms {1e3 * np.sqrt(np.mean(err ** 2)):.2f} mrad, "
          f"max {1e3 * err.max():.2f} mrad")
    assert len(err) > 10 and err.max() < 0.05, "the peer follows the reference closely"
    assert np.max(np.abs(client.q() - (q0 + np.array([0.4, 0, 0, 0.3, 0, 0, 0])))) < 5e-3


def test_gripper_home_move_grasp(client: ArmClient) -> None:
    G = R.GripperCommand
    client.gripper(G.HOMING, 0.0)  # franky-sim's homing calibrates where the fingers are
    moved = client.gripper(G.MOVE, 0.07)
    assert abs(moved.width - 0.07) < 0.005 and not moved.is_moving
    grasp = client.gripper(G.GRASP, 0.0, force=20.0)
    assert grasp.width < 0.01 and grasp.force == 20.0
    client.gripper(G.MOVE, 0.08)


def test_out_of_limit_target_is_refused(client: ArmClient) -> None:
    q = client.q()
    cid = client.new_id()
    client.pub_target.put(R.JointTarget(command_id=cid, position=list(UPPER + 0.3)))
    r = client.result(cid)
    assert not r.accepted and r.code == R.POSITION_LIMIT and r.message
    assert np.max(np.abs(client.q() - q)) < 0.01


def test_stream_watchdog_brakes_the_arm(client: ArmClient) -> None:
    q0 = client.q()
    cid = client.new_id()
    end = time.monotonic() + 1.0
    while time.monotonic() < end:  # 50 Hz wall; then the targets stop
        client.pub_stream.put(R.JointStreamTarget(command_id=cid, velocity=[0.2] + [0.0] * 6))
        time.sleep(0.02)
    assert client.result(cid).accepted
    client.ms.wait_latest(60.0, lambda m: m.command_id == cid and m.phase == R.MotionState.STOPPED)
    assert client.q()[0] > q0[0] + 0.01, "the stream moved the arm"
    client.status.wait_latest(5.0, lambda m: any(c.name == "stream_watchdog" and c.value >= 1 for c in m.counters))


def test_losing_the_lease_holder_brakes_the_arm(client: ArmClient, gateway: tuple[BusConfig, Proc]) -> None:
    q0 = client.q()
    ctl = Node(f"ctl-{ARM}", gateway[0])
    time.sleep(0.5)
    traj = R.JointTrajectory(command_id=client.new_id())
    traj.points.add(position=list(q0), time_from_start_s=0.0)
    traj.points.add(position=list(q0 - np.array([0.6, 0, 0, 0, 0, 0, 0])), time_from_start_s=8.0)
    ctl.publisher(keys.JOINT_TRAJECTORY, R.JointTrajectory, arm=ARM).put(traj)
    assert client.result(traj.command_id).accepted
    client.ms.wait_latest(60.0, lambda m: m.command_id == traj.command_id and m.progress > 0.1)
    ctl.close()
    stopped = client.ms.wait_latest(30.0, lambda m: m.phase == R.MotionState.STOPPED)
    assert stopped.command_id == 0
    assert 0.02 < q0[0] - client.q()[0] < 0.55, "braked part-way"


def test_recover_while_running_is_accepted(client: ArmClient) -> None:
    cid = client.new_id()
    client.node.publisher(keys.RECOVER, R.RecoverCommand, arm=ARM).put(R.RecoverCommand(command_id=cid))
    r = client.result(cid)
    assert r.accepted and "nothing to recover" in r.message
    assert r.command_type == "pickbus.v1.RecoverCommand"


def test_pickbus_status_shows_bridge_kind_real(gateway: tuple[BusConfig, Proc]) -> None:
    out = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "status", "--json"], env=proc_env(gateway[0]),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    rows = {r["name"]: r for r in json.loads(out.stdout)["services"]}
    assert rows["gateway"]["bridge_kind"] == "real" and rows["gateway"]["phase"] == "running"


def test_killed_simulator_is_a_fault_and_the_gateway_does_not_hang(client: ArmClient, franky: Proc,
                                                                  gateway: tuple[BusConfig, Proc]) -> None:
    franky.popen.send_signal(signal.SIGKILL)
    franky.popen.wait(timeout=10.0)
    st = client.status.wait_latest(60.0, lambda m: m.state == common_pb2.ServiceStatus.FAULT)
    assert st.phase == "fault" and st.state_reason and st.bridge_kind == "real"
    cid = client.new_id()
    client.pub_target.put(R.JointTarget(command_id=cid, position=list(client.q())))
    r = client.result(cid)
    assert not r.accepted and r.code == R.NOT_READY
    assert "running -> fault" in gateway[1].log()
    # still answering on the bus (status keeps coming), and it stops on SIGTERM (the fixture checks rc 0)
    client.status.drain()
    assert client.status.recv(timeout_s=5.0).state == common_pb2.ServiceStatus.FAULT


def test_reflex_then_recover_over_the_bus(router: str, franky: Proc, gateway: tuple[BusConfig, Proc]) -> None:
    """A reflex ends control (the fault point gateway.reflex: franky-sim itself never reflexes):
    fault, motions refused NOT_READY; ``Arm.recover()`` runs libfranka's automatic error recovery on
    the peer; fault -> recovering -> running, and the arm moves again."""
    assert gateway[1].stop() == 0, "the module's gateway stops cleanly (franky-sim takes one client)"
    sim = start_franky_sim()   # the module's franky-sim was killed by the test before
    bus = BusConfig(cell="gwrecover", connect=(router,))
    env = proc_env(bus)
    env["PICKBUS_FAULTS"] = "gateway.reflex"
    gw = start_proc("gateway-reflex", [sys.executable, "-m", "pickbus.cli.main", "gateway", "--robot-ip", "127.0.0.1",
                                       "--model", "fr3", "--realtime-ignore", "--arm", ARM, "--no-gripper"], env=env)
    try:
        with Node("recover-client", bus) as node:
            cl = ArmClient(node, ARM, truth=False)
            cl.status.wait_latest(90.0, lambda m: m.phase == "running")
            q0 = cl.q()
            cid = cl.new_id()
            cl.pub_target.put(R.JointTarget(command_id=cid, position=list(q0 + np.array([0.1, 0, 0, 0, 0, 0, 0]))))
            assert cl.result(cid).accepted   # checked and accepted; its first cycle ends in the reflex
            st = cl.status.wait_latest(60.0, lambda m: m.state == common_pb2.ServiceStatus.FAULT)
            assert st.phase == "fault" and "injected reflex" in st.state_reason
            cid = cl.new_id()
            cl.pub_target.put(R.JointTarget(command_id=cid, position=list(q0)))
            r = cl.result(cid)
            assert not r.accepted and r.code == R.NOT_READY and "reflex" in r.message
            arm = Arm(node, ARM)
            arm.recover()   # the client API (under the arm's lease); raises MotionError if it could not recover
            cl.status.wait_latest(60.0, lambda m: m.phase == "running" and m.state == common_pb2.ServiceStatus.RUNNING)
            log = gw.log()
            assert "running -> fault (reflex: injected reflex" in log
            assert "fault -> recovering (recover command" in log and "recovering -> running" in log
            goal = q0 + np.array([0.1, 0, 0, 0, 0, 0, 0])
            arm.move_to_joints(goal, timeout_s=120.0)
            assert np.max(np.abs(cl.q() - goal)) < 5e-3, "moves again after the recovery"
    finally:
        assert gw.stop() == 0, gw.log()[-3000:]
        sim.stop()


def test_the_loop_in_a_thread_still_moves_the_arm(router: str, franky: Proc) -> None:
    """``--control thread`` (the loop in a thread of the gateway, for comparison): it connects, runs
    and moves the arm as the default process layout does."""
    sim = start_franky_sim()
    bus = BusConfig(cell="gwthread", connect=(router,))
    gw = start_proc("gateway-thread", [sys.executable, "-m", "pickbus.cli.main", "gateway", "--robot-ip", "127.0.0.1",
                                       "--model", "fr3", "--realtime-ignore", "--arm", ARM, "--no-gripper",
                                       "--control", "thread"], env=proc_env(bus))
    try:
        with Node("thread-client", bus) as node:
            cl = ArmClient(node, ARM, truth=False)
            cl.status.wait_latest(90.0, lambda m: m.phase == "running")
            goal = np.clip(cl.q() + np.array([0.1, -0.1, 0, 0.1, 0, 0, 0]), LOWER + 0.05, UPPER - 0.05)
            js = cl.move(goal, timeout_s=120.0)
            assert np.max(np.abs(np.asarray(js.position) - goal)) < 5e-3
            assert "own process" not in gw.log() and "idle -> running" in gw.log()
    finally:
        assert gw.stop() == 0, gw.log()[-3000:]
        sim.stop()
