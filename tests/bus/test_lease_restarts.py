"""Commands across a bridge restart and a router restart, counted (issue 28: the replay's class of
break, a lease that does not survive the boundary, looked for elsewhere).

- ``pickbus send`` before and after a sim restart: every send accepted (it takes the lease per call).
- The course layer (a :class:`CourseSession` and its ``ArmController``, as a course script uses
  them) across a sim restart: every move the script asks for after the restart runs; the first one
  is refused ``NOT_LEASE_HOLDER`` (its lease is from the old bridge run), the layer acquires the
  lease again and sends it again (never a takeover): no move is silently lost.
- An :class:`Arm` (the strategies' client) across a router restart: the bridge saw the holder's
  token go (the lease is released, the arm brakes), the client drops its id on the bridge's free
  ``lease_state`` and its next motions acquire a new lease; every motion asked for runs, and the
  refusals meanwhile are ``NOT_LEASE_HOLDER`` only, each followed by an acquired lease.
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
from pickbus.client import Arm, MotionError
from pickbus.course.arm import ArmController
from pickbus.course.session import CourseSession, install
from pickbus.testing.procs import Proc, start_proc
from pickbus.testing.security import TestBus, wait_port
from pickbus.v1 import robot_pb2 as R

pytestmark = pytest.mark.slow  #: one of the longest files: handed out first under xdist (tests/conftest.py)

ARM = "blue"
SIM = [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "1", "--teams", ARM]


class Cell:
    """A router and a sim that the tests restart."""

    def __init__(self, tb: TestBus) -> None:
        self.tb = tb
        self.sim = start_proc("sim-restarts", SIM, env=tb.env())
        self.runs = 1
        self.watch = Node("tests-watch", tb.config(), liveliness=False)
        self.results: Subscriber[R.CommandResult] = self.watch.subscribe(keys.COMMAND_RESULT, R.CommandResult,
                                                                         queue_size=1024, arm=ARM)
        self.wait_sim()

    def wait_sim(self) -> int:
        """Wait for a joint state (the sim is up and this watcher connected); returns its stamp (ns)."""
        js = self.watch.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=ARM).recv(timeout_s=120.0)
        return int(js.header.stamp_ns)

    def restart_sim(self) -> None:
        if self.sim.stop() != 0:
            raise AssertionError("the sim did not stop cleanly:\n" + self.sim.log()[-3000:])
        self.runs += 1
        self.sim = start_proc(f"sim-restarts-{self.runs}", SIM, env=self.tb.env())
        self.wait_sim()

    def restart_router(self) -> None:
        self.tb.router.stop()
        self.tb.router = start_proc("router-2", [sys.executable, "-m", "pickbus.cli.main", "router", "--listen",
                                                 self.tb.endpoint], env=self.tb.env())
        wait_port(self.tb.endpoint)

    def answers(self) -> list[R.CommandResult]:
        return self.results.drain()

    def close(self) -> None:
        self.watch.close()
        rc = self.sim.stop()
        assert rc == 0, self.sim.log()[-3000:]


@pytest.fixture()
def cell(tmp_path: Path) -> Iterator[Cell]:
    with TestBus(tmp_path, cell="leaserestarts", secure=False) as tb:
        c = Cell(tb)
        try:
            yield c
        finally:
            c.close()


def _send(tb: TestBus, *values: str) -> dict[str, object]:
    p = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "send", "joints", "--arm", ARM, "--timeout", "30",
                        *values], env=tb.env(), capture_output=True, text=True, timeout=180)
    lines = [json.loads(ln) for ln in p.stdout.splitlines() if ln.startswith("{")]
    return {"rc": p.returncode, **(lines[0] if lines else {"error": p.stderr[-2000:]})}


def _q(cell: Cell) -> np.ndarray:
    js = cell.watch.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=ARM).recv(timeout_s=60.0)
    return np.asarray(js.position, float)


def test_pickbus_send_across_a_sim_restart(cell: Cell) -> None:
    q0 = _q(cell)
    sent = []
    for run in range(2):
        for dq in (0.05, 0.0):
            sent.append(_send(cell.tb, *[f"{v:.6f}" for v in q0 + np.array([dq, 0, 0, 0, 0, 0, 0])]))
        if run == 0:
            cell.restart_sim()
    assert [s["rc"] for s in sent] == [0, 0, 0, 0], sent
    assert all(s.get("accepted") for s in sent), sent


def test_course_moves_across_a_sim_restart(cell: Cell) -> None:
    s = CourseSession(ARM, cell.tb.config())
    try:
        if not s.node.clock.wait_for_sim(90.0):
            raise AssertionError("no sim clock")
        s.start()
        install(s)
        arm = ArmController()
        q0 = arm.get_positions()
        goals = [q0 + np.array([d, 0, 0, 0, 0, 0, 0]) for d in (0.08, 0.0, 0.08)]
        old = s.arm.lease.id
        cell.answers()
        for g in goals[:2]:
            arm.safe_move_to_position(g, timeout=30.0)
        before = cell.answers()
        cell.restart_sim()
        for g in goals:   # the script goes on as if nothing happened
            arm.safe_move_to_position(g, timeout=30.0)
        after = cell.answers()
        assert [r.accepted for r in before] == [True, True], before
        accepted = [r for r in after if r.accepted]
        refused = [r for r in after if not r.accepted]
        assert len(accepted) == len(goals), (accepted, refused)
        assert all(r.code == R.NOT_LEASE_HOLDER and "bridge run" in r.message for r in refused), refused
        assert len(refused) <= 1, "one refusal of the old lease, then the lease is acquired again"
        assert s.arm.lease.id and s.arm.lease.id != old
        assert float(np.max(np.abs(arm.get_positions() - goals[-1]))) < 5e-3, "the last move ran"
    finally:
        install(None)
        s.close()


def test_arm_motions_across_a_router_restart(cell: Cell) -> None:
    with Node("ctl-router", cell.tb.config()) as node:
        arm = Arm(node, ARM)
        q0 = arm.state(timeout_s=60.0).q
        old = arm.lease.acquire()
        goals = [q0 + np.array([d, 0, 0, 0, 0, 0, 0]) for d in (0.06, 0.0, 0.06)]
        arm.move_to_joints(goals[0], timeout_s=30.0)
        cell.restart_router()
        # the arm's own session back too (each session reconnects in its own time; a command put before
        # its subscriptions were back at the router had its result lost, under three test workers)
        arm.state(timeout_s=60.0, newer_than_ns=cell.wait_sim())
        refusals: list[str] = []
        done = 0
        deadline = time.monotonic() + 120.0
        while done < len(goals) and time.monotonic() < deadline:   # a strategy retries a refused motion
            try:
                arm.move_to_joints(goals[done], timeout_s=30.0)
                done += 1
            except MotionError as exc:
                refusals.append(f"{exc.code}: {exc.message}")
                time.sleep(0.2)
        assert done == len(goals), refusals
        assert all(r.startswith("NOT_LEASE_HOLDER") for r in refusals), refusals
        assert arm.lease.id and arm.lease.id != old, "a new lease after the router restart"
