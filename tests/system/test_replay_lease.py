"""A recorded match replayed onto live bridges (issue 28): every recorded command accepted.

One short static match is recorded (module fixture). Its blue arm's commands are replayed with
``pickbus play`` (through the gateway bench's replay: moved to the first configuration, played in
segments, realigned after the guarded moves the sim's bridge braked on contact) onto a fresh sim bridge under
``secure`` (a new bridge run, so a new lease epoch; the player with its own identity and
credentials) and onto the gateway against franky-sim. Counted, not sampled: every recorded command
is relayed with the player's lease and accepted, every recorded motion arrives or is braked by the
bridge's contact guard (a guarded move meeting its block, as in the recording; the guard travels
with the recorded trajectory), but for the one the recorded match ended in
(``recording_ended``: the sim's did not arrive either); while the player holds the lease a command
carrying the recorded (old) lease from another client is refused, and so is one after the replay,
and ``--no-lease`` still plays the recorded lease, refused as not from this bridge run. (Which
recorded keys get the player's lease: tests/unit/test_replay_lease.py.)
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

from bridge.real.config import load_config, spec_for
from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.mcap.reader import Recording as McapRecording
from pickbus.testing.arm_client import ArmClient
from pickbus.testing.franky import FRANKY_SIM, peer_rtf, start_franky_sim, start_gateway
from pickbus.testing.match_runner import run_match
from pickbus.testing.procs import start_proc
from pickbus.testing.replay import COMMAND_KEYS, Recording, compare, play, read_recording, replay
from pickbus.testing.replay_outcomes import COMPLETED
from pickbus.testing.security import TestBus
from pickbus.v1 import common_pb2, robot_pb2 as R
from pickbus.world.config import load_world
from services.recorder.play_arrivals import plan_arrivals

pytestmark = pytest.mark.realtime  #: against a wall-clock peer: one at a time (`make test`'s second pass)
ARM = "blue"
MOTIONS = ("joint_target", "joint_trajectory")


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Recording]:
    """A 20 s static match of seed 0 (26 commands: 9 targets, 9 trajectories, 8 gripper commands; guarded
    moves braked on contact), recorded once for every replay here."""
    out = tmp_path_factory.mktemp("replay-lease")
    path = out / "match.mcap"
    run_match(["--seed", "0", "--strategy", "static", "--duration", "20", "--record", str(path),
               "--logs", str(out / "logs")])
    rec = read_recording(path, ARM)
    assert any(k in MOTIONS for _, k, _ in rec.commands)
    assert rec.sim_guard_stopped, "the recorded guarded moves were braked by the sim's contact guard"
    assert all(getattr(m, "lease", "") for m in rec.messages.values()), "the recorded commands carry a lease"
    return path, rec


def _recorded_lease(rec: Recording) -> str:
    return str(next(m.lease for m in rec.messages.values() if getattr(m, "lease", "")))


class _Intruder:
    """Another client on the bus: once the player holds the arm's lease, it sends a joint target
    with the recorded lease and one with none (both must be refused: the player's lease is exclusive)."""

    def __init__(self, node: Node, old_lease: str) -> None:
        self.node = node
        self.old = old_lease
        self.results: dict[int, R.CommandResult] = {}
        self._res = node.subscribe(keys.COMMAND_RESULT, R.CommandResult, queue_size=256, arm=ARM)
        self._state = node.subscribe(keys.LEASE_STATE, R.LeaseState, queue_size=4, arm=ARM)
        self._pub = node.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM)
        self._js = node.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=ARM)
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def send(self, cid: int, lease: str, timeout_s: float = 30.0) -> R.CommandResult:
        q = list(self._js.wait_latest(10.0).position)
        self._pub.put(R.JointTarget(command_id=cid, position=q, lease=lease))
        deadline = time.monotonic() + timeout_s
        while cid not in self.results:
            self.results.update({r.command_id: r for r in self._res.drain()})
            if time.monotonic() > deadline:
                raise TimeoutError(f"no answer to the intruder's command {cid}")
            time.sleep(0.02)
        return self.results[cid]

    def _run(self) -> None:
        self._state.wait_latest(600.0, lambda s: s.holder == "player")
        self.send(990001, self.old)
        self.send(990002, "")


def _check_counts(fig: dict[str, Any], rec: Recording) -> None:
    """Every recorded command relayed and accepted, every recorded motion completed."""
    n = len(rec.commands)
    assert fig["replay_relayed_lease"] == n, fig
    assert fig["replay_commands_answered"] == n and fig["replay_commands_accepted"] == n, \
        (fig["replay_commands_accepted"], n, fig["replay_refused_sim_accepted"])
    assert fig["replay_motions_accepted"] == fig["replay_motions"] == sum(1 for _, k, _ in rec.commands if k in MOTIONS)
    last = [c for _, k, c in rec.commands if k != "gripper_command"][-1]
    for e in fig["replay_motions_not_completed"]:   # only the motion the recorded match ended in, explained
        assert e["outcome"] == "recording_ended" and e["command_id"] == last[1], e
    assert fig["replay_motions_accepted_completed"] + len(fig["replay_motions_not_completed"]) == fig["replay_motions"]
    for e in fig["replay_motions_stopped_by_recorded_stop"] + fig["replay_motions_stopped_by_guard"]:
        assert "guarded move" in e["reason"], e   # explained: a guarded move, as recorded


def _check_intruder(intruder: _Intruder) -> None:
    intruder.thread.join(60.0)
    old, none = intruder.results.get(990001), intruder.results.get(990002)
    assert old is not None and not old.accepted and old.code == R.NOT_LEASE_HOLDER and "bridge run" in old.message, old
    assert none is not None and not none.accepted and none.code == R.NOT_LEASE_HOLDER and "player" in none.message, none
    after = intruder.send(990003, intruder.old)
    assert not after.accepted and after.code == R.NOT_LEASE_HOLDER and "bridge run" in after.message, after


def test_replay_onto_a_fresh_sim_accepts_every_recorded_command(recording: tuple[Path, Recording],
                                                                tmp_path: Path) -> None:
    path, rec = recording
    with TestBus(tmp_path, cell="replaysim", secure=True) as tb:
        # at twice real time: both plays follow the sim's clock (--follow-clock), so the speed changes
        # the wall time of the replay, not what arrives when in sim time
        sim = start_proc("sim-replay", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--seed", "0",
                                        "--speed", "2", "--teams", ARM], env=tb.env())
        try:
            bus = tb.config("tests")
            with Node("tests", bus) as node:
                cl = ArmClient(node, ARM, truth=False)
                cl.js.wait_latest(90.0)
                # --no-lease: today's behaviour, the recorded lease refused as not from this bridge run
                cl.move(rec.q_start, timeout_s=120.0)
                cl.res.drain()
                summary = play(path, rec, bus, ARM, 1.0, None, rec.t_first + 3_000_000_000, tb.env(), lease=False,
                                follow_clock=True)
                assert summary["replay_relayed_lease"] == 0
                answers = cl.res.drain()
                assert answers and all(not r.accepted and "bridge run" in r.message for r in answers), answers

                intruder = _Intruder(node, _recorded_lease(rec))
                spec = spec_for(load_config(None, model="panda"), load_world())   # the sim's Panda limits
                # timed on the sim's clock (--follow-clock): however slow the sim runs, no command comes early;
                # at 0.8 of the recorded pace, as the bench replays (open loop: the recorded client sent its
                # next motion a few ms of sim time after the arrival, and this arm need not arrive as soon)
                watch = replay(path, rec, bus, node, cl, ARM, 0.8, spec, env=tb.env(), follow_clock=True)
                fig = compare(rec, watch, spec)
                print({k: v for k, v in fig.items() if k != "replay_realigned"})
                _check_intruder(intruder)
                _check_counts(fig, rec)
        finally:
            assert sim.stop() == 0


def test_the_arrival_plan_holds_each_command_for_the_end_of_the_motion_before(
        recording: tuple[Path, Recording]) -> None:
    """``pickbus play --after-arrivals`` reads the recorded motion states: each motion the static
    strategy sent once its last one had ended waits for that one (a sim-recorded end before it); the
    only others are the first and those sent on a contact, while the guard braked the one before
    (a preemption keeps its recorded time); gripper commands after a motion's end wait too."""
    path, rec = recording
    mcap = McapRecording(path)
    try:
        cids = [cid for cid, ch in mcap.channels.items()
                if any(ch.topic.endswith(f"/robot/{ARM}/{k}") for k in COMMAND_KEYS)]
        plan = plan_arrivals(mcap, cids, mcap.statistics.message_start_time, mcap.statistics.message_end_time)
    finally:
        mcap.close()
    seq = list(plan.motions.items())   # in recorded order
    assert [i for _, (_, i) in seq] == [c[1] for _, k, c in rec.commands if k in MOTIONS]
    ended = {R.MotionState.ARRIVED, R.MotionState.STOPPED}
    for n, (k, (arm, _)) in enumerate(seq):
        prev = seq[n - 1][1][1] if n else None
        if k in plan.holds:
            h = plan.holds[k]
            assert (h.arm, h.after_id) == (arm, prev) and h.delay_ns >= 0, h
            assert rec.sim_phases[h.after_id] & ended, h
        else:
            assert prev is None or prev in rec.sim_guard_stopped, (k, prev)
    held = sum(1 for k, _ in seq if k in plan.holds)
    assert held >= len(seq) - 1 - len(rec.sim_guard_stopped), plan.holds
    assert len(plan.holds) > held, "gripper commands after a motion's end are held too"


@pytest.fixture()
def gateway_bus(tmp_path: Path) -> Iterator[tuple[TestBus, int]]:
    if not FRANKY_SIM.exists():
        pytest.skip(f"franky-sim not installed at {FRANKY_SIM} (make franky-sim)")
    franky = start_franky_sim()
    tb = TestBus(tmp_path, cell="replaygw", secure=False)
    gw = start_gateway(tb.config(), "fr3", "process")
    try:
        yield tb, gw.popen.pid
    finally:
        rc = gw.stop()
        franky.stop()
        tb.close()
        assert rc == 0, gw.log()[-3000:]


def test_replay_onto_the_gateway_accepts_every_recorded_command(recording: tuple[Path, Recording],
                                                                gateway_bus: tuple[TestBus, int]) -> None:
    path, rec = recording
    tb, pid = gateway_bus
    bus = tb.config()
    with Node("tests", bus) as node:
        svc = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service="gateway")
        svc.wait_latest(90.0, lambda m: m.pid == pid and m.phase == "running")
        cl = ArmClient(node, ARM, truth=False)
        # the peer runs slower than real time, and slower still when the machine gets busier during the
        # replay: each motion waits for the last one's end on the gateway (--after-arrivals; open loop at
        # 0.6 of the peer's start-up factor a CI run at load 10 once sent one motion early, and at 0.4,
        # the margin kept until then, the replay took 65 s), the recorded delays at the peer's pace
        rate = round(min(1.0, peer_rtf(svc, pid)), 3)
        intruder = _Intruder(node, _recorded_lease(rec))
        spec = spec_for(load_config(None, model="fr3"), load_world())
        fig = compare(rec, replay(path, rec, bus, node, cl, ARM, rate, spec, after_arrivals=True), spec)
        print({k: v for k, v in fig.items() if k != "replay_realigned"})
        assert fig["replay_arrival_waits"] > 0 and fig["replay_arrival_timeouts"] == 0, fig
        _check_intruder(intruder)
        _check_counts(fig, rec)
