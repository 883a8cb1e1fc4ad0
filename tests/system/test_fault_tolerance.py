"""Faults injected one after another into one real match, and a strategy swapped for another policy.

One ``pickbus match`` (every service its own process, the launcher's restart policies, a recording
folder) on a fixed seed, periodic policy. An observer on the bus (:class:`pickbus.testing.observer.
Observer`) watches the arm's joints, the services' tokens and statuses. Injected in turn, each once the
previous one has recovered: SIGKILL the strategy (the bridge brakes and holds until the restarted one
takes the lease; it resumes the match from the bus), SIGKILL perception (the strategy reports DEGRADED
meanwhile; perception is restarted), SIGSTOP kinematics for 3 s, SIGKILL the Zenoh router (restarted
on its port, everyone reconnects). Then ``pickbus swap strategy-blue --set policy=predictive``: the
predictive policy takes over the arm (its phases, its motions). The match ends with the referee's
final score; the arm never left its limits; the recording is readable and the killed services' gaps
are in it. ``pickbus bench faults`` covers every fault (a match each or all in one).
"""

from __future__ import annotations

import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

from pickbus.bus import keys
from pickbus.errors import BusTimeout
from pickbus.testing.fault_injection import FaultResult, fault_visible, inject, recorded_statuses
from pickbus.testing.match_runner import MatchProcess, MatchRunner
from pickbus.testing.observer import Observer
from pickbus.v1 import common_pb2, lockstep_pb2, match_pb2

pytestmark = pytest.mark.slow

SEED = 1
#: the faults take a wall-dependent share of it (a router restart frees the lease: a placement is
#: redone); the swap comes after them, at 70-105 s, and its predictive successor must reach the disk
DURATION = 160.0
FAULTS = ("kill-strategy", "kill-perception", "sigstop", "router")
PREDICTIVE_PHASES = {"OBSERVE_TURNTABLE", "CHOOSE_TARGET", "INTERCEPT"}
PARTICIPANTS = {"gripper", "perception-blue", "referee", "strategy-blue"}  #: the match's lockstep barrier


@pytest.fixture(scope="module")
def faulted() -> Iterator[dict[str, Any]]:
    os.environ.setdefault("PICKBUS_RUN_DIR", tempfile.mkdtemp(prefix="pickbus-run-"))
    work = Path(tempfile.mkdtemp(prefix="pickbus-fault-test-"))
    m = MatchProcess(work, "match", SEED, "periodic", DURATION)
    out: dict[str, Any] = {"dir": m.dir}
    obs: Observer | None = None
    try:
        info = m.launcher()
        obs = Observer(str(info["cell"]), str(info["endpoint"]))
        phases: list[tuple[float, str, int]] = []
        states: list[match_pb2.StrategyState] = []

        def on_status(s: common_pb2.ServiceStatus) -> None:
            phases.append((time.monotonic(), s.phase, s.pid))

        obs.node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, on_status, service="strategy-blue")
        obs.node.subscribe(keys.STRATEGY_STATE, match_pb2.StrategyState, states.append, arm="blue", queue_size=1)
        lock = obs.node.subscribe(keys.LOCKSTEP_STATE, lockstep_pb2.LockstepState, queue_size=1)
        results: list[FaultResult] = []
        t_next = 20.0
        for name in FAULTS:
            assert obs.wait_time(t_next, m.alive), f"the match ended early; see {m.dir}"
            results.append(inject(name, m, obs))
            t_next = obs.match_time() + 6.0
        assert obs.wait_time(max(t_next, 70.0), m.alive), f"the match ended early; see {m.dir}"
        back: lockstep_pb2.LockstepState | None
        try:   # the barrier after the faults (the router's last): every participant back in it
            back = lock.wait_latest(60.0, lambda s: PARTICIPANTS <= {p.participant for p in s.participants
                                                                     if p.in_barrier})
        except BusTimeout:
            back = lock.latest()
        out["barrier_after_faults"] = sorted(p.participant for p in back.participants if p.in_barrier) if back else []
        p = MatchRunner(timeout_s=300.0).run(["swap", "strategy-blue", "--set", "policy=predictive",
                                              "--launcher", str(m.proc.pid)])
        out["swap"] = p.result or {"stderr": p.stderr}
        out["swap_rc"] = p.returncode
        out["swapped_at"] = time.monotonic()
        out["result"] = m.result(timeout_s=300.0 + DURATION * 30.0)
        out.update(results=results, phases=phases, states=states, violations=obs.limit_violations,
                   cell=str(info["cell"]))
        yield out
    finally:
        if obs is not None:
            obs.close()
        if m.proc.poll() is None:
            m.kill()


def _by_name(faulted: dict[str, Any]) -> dict[str, FaultResult]:
    return {r.name: r for r in faulted["results"]}


def test_the_match_ends_with_a_score_and_the_arm_stays_in_its_limits(faulted: dict[str, Any]) -> None:
    res = faulted["result"]
    assert res.get("rc") == 0 and "error" not in res, f"{res}; see {faulted['dir']}"
    assert res["score"] > 0, res
    assert faulted["violations"] == 0
    assert {"strategy-blue", "perception-blue", "router"} <= set(res["restarts"]), res["restarts"]


def test_every_faulted_service_rejoins(faulted: dict[str, Any]) -> None:
    for name, r in _by_name(faulted).items():
        assert r.rejoined, f"{name}: {r}; see {faulted['dir']}"
        assert r.limit_violations == 0, f"{name}: {r}"


def test_the_bridge_brakes_and_holds_while_the_strategy_is_gone(faulted: dict[str, Any]) -> None:
    r = _by_name(faulted)["kill-strategy"]
    assert r.brake_held, f"the arm moved at {r.brake_max_speed} rad/s with no strategy; see {faulted['dir']}"


def test_every_participant_is_back_in_the_lockstep_barrier_after_the_faults(faulted: dict[str, Any]) -> None:
    """Killed, restarted or cut off by the router's restart, each participant rejoins the barrier, so
    the clock waits for it again (the sim once ignored a process whose token had vanished for good)."""
    assert faulted["barrier_after_faults"] == sorted(PARTICIPANTS), f"{faulted['barrier_after_faults']}; see {faulted['dir']}"


def test_a_service_whose_dependency_is_missing_reports_degraded(faulted: dict[str, Any]) -> None:
    r = _by_name(faulted)["kill-perception"]
    assert "strategy-blue" in r.degraded, r


def test_the_strategy_publishes_its_state_and_the_restarted_one_resumes(faulted: dict[str, Any]) -> None:
    states: list[match_pb2.StrategyState] = faulted["states"]
    assert states and all(s.team == "blue" for s in states)
    assert max(s.stack_count for s in states) >= 1
    log = (faulted["dir"] / "logs" / "strategy-blue.log").read_text()
    resumes = [json.loads(ln) for ln in log.splitlines() if '"event": "resume"' in ln]
    assert resumes, "no strategy resumed"
    assert any(r["seeded"] for r in resumes), resumes  # the predecessor's state, through the launcher's latch


def test_a_different_policy_takes_over_after_a_swap(faulted: dict[str, Any]) -> None:
    assert faulted["swap_rc"] == 0 and faulted["swap"]["ok"], faulted["swap"]
    assert faulted["swap"]["stopped_first"]
    new_pid = faulted["swap"]["new_pid"]
    # the swapped-in process's own transitions (its log lines carry its pid): a status sample can miss
    # a phase that lasts less than a status period, the log does not
    log = (faulted["dir"] / "logs" / "strategy-blue.log").read_text()
    records = [json.loads(ln) for ln in log.splitlines() if ln.startswith("{")]
    after = {r["dst"] for r in records if r.get("event") == "transition" and r.get("pid") == new_pid}
    assert "RESUME" in after and after & PREDICTIVE_PHASES, after
    seen = {ph for t, ph, pid in faulted["phases"] if pid == new_pid}
    assert seen & PREDICTIVE_PHASES, seen  # and its status on the bus says so
    sim = (faulted["dir"] / "logs" / "sim-match.log").read_text()
    assert "lease holder gone" in sim


def test_the_recording_is_readable_and_shows_the_gaps(faulted: dict[str, Any]) -> None:
    rec = faulted["dir"] / "rec"
    ok, nfiles, samples = recorded_statuses(rec, faulted["cell"], ["strategy-blue", "perception-blue", "router"])
    assert ok and nfiles >= 1
    by = _by_name(faulted)
    for name, svc in (("kill-strategy", "strategy-blue"), ("kill-perception", "perception-blue")):
        seen, gap = fault_visible("kill", samples[svc], by[name].wall_from, by[name].wall_to)
        assert seen, f"{name}: neither a gap ({gap} s) nor a new pid in {svc}'s status"
