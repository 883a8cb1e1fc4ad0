"""The ``secure`` profile: authentication (user/password + mutual TLS) and the ACL generated from
the key table, on a real router with real sessions and a real sim.

- no, wrong or foreign credentials (a certificate from another CA) are refused at connection;
- an authenticated identity without the rule puts on the command keys: the bridge never sees the
  sample (its ``received`` counter does not move) and the arm does not move;
- the strategy's identity cannot read ``sim/truth`` (the referee's can);
- ``pickbus match-start`` (the operator) and the referee start a match, the strategy cannot;
- the ACL is generated from the key table: only the truth readers have a rule on ``sim/truth``
  (tests/unit/test_security.py);
- a short match under ``secure`` scores as without it on the same seed (the plain one is the
  session's ``typical_static_match``, which tests/system/test_realism_match.py reads too).
(A second authorised client without the lease is refused NOT_LEASE_HOLDER: tests/bus/test_lease.py,
which runs plain and secure.)
"""

from __future__ import annotations

import concurrent.futures
import subprocess
import sys
import time
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusError
from pickbus.security import make_secrets
from pickbus.testing.match_runner import MatchRun, run_match
from pickbus.testing.procs import Proc, plain_env, start_proc
from pickbus.testing.security import TestBus
from pickbus.cli.match import match_cell
from pickbus.cli.match_start import start_message
from pickbus.v1 import common_pb2, match_pb2, robot_pb2 as R, sim_pb2

ARM = "blue"


@pytest.fixture(scope="module")
def secure(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[TestBus, Proc]]:
    tb = TestBus(tmp_path_factory.mktemp("secure"), cell="securecell", secure=True)
    sim = start_proc("sim-secure", [sys.executable, "-m", "pickbus.cli.main", "sim", "--no-camera", "--speed", "1",
                                    "--teams", ARM], env=tb.env())
    try:
        with Node("tests", tb.config("tests")) as probe:
            probe.subscribe(keys.JOINT_STATE, R.JointState, arm=ARM).recv(timeout_s=90.0)
        yield tb, sim
    finally:
        sim.stop()
        tb.close()


def _opens(cfg: BusConfig) -> str:
    """"opened" if a session with ``cfg`` is accepted, else the refusal."""
    try:
        with Node("tests", cfg, clock=False, liveliness=False):
            return "opened"
    except BusError as exc:
        return f"refused: {exc}"


def test_no_wrong_or_foreign_credentials_are_refused(secure: tuple[TestBus, Proc], tmp_path: Path) -> None:
    tb, _ = secure
    assert tb.secrets is not None
    good = tb.config("tests").for_identity("tests")
    assert good.user == "tests" and good.tls_cert
    other = tmp_path / "other-ca"   # a whole other CA, its own certificates
    make_secrets(other, tb.cell, ["tests"])
    tries = {
        "good": good,
        "no credentials": BusConfig(cell=tb.cell, connect=(tb.endpoint,), secrets=""),
        "tls, no password": BusConfig(cell=tb.cell, connect=(tb.endpoint,), secrets="", tls_ca=good.tls_ca,
                                      tls_cert=good.tls_cert, tls_key=good.tls_key),
        "wrong password": BusConfig(cell=tb.cell, connect=(tb.endpoint,), secrets="", user="tests",
                                    password="not-the-password", tls_ca=good.tls_ca, tls_cert=good.tls_cert,
                                    tls_key=good.tls_key),
        "certificate from another CA": BusConfig(cell=tb.cell, connect=(tb.endpoint,), secrets="", user="tests",
                                                 password=good.password, tls_ca=good.tls_ca,
                                                 tls_cert=str(other / "tests" / "cert.pem"),
                                                 tls_key=str(other / "tests" / "key.pem")),
    }
    with concurrent.futures.ThreadPoolExecutor(len(tries)) as pool:   # each refusal waits for its connect timeout
        got = dict(zip(tries, pool.map(_opens, tries.values())))
    assert got.pop("good") == "opened"
    assert all(v.startswith("refused") for v in got.values()), got


def _received(node: Node) -> int:
    st = node.subscribe(keys.ROBOT_STATUS, common_pb2.ServiceStatus, queue_size=1, arm=ARM)
    m = st.recv(timeout_s=15.0)
    st.undeclare()
    return {c.name: c.value for c in m.counters}.get("received", 0)


@pytest.mark.parametrize("identity", ["kinematics", "perception-blue", "strategy-red"])
def test_an_identity_without_the_rule_cannot_move_the_arm(secure: tuple[TestBus, Proc], identity: str) -> None:
    tb, _ = secure
    with Node("tests", tb.config("tests")) as watch, Node(identity, tb.config(identity)) as intruder:
        js = watch.subscribe(keys.JOINT_STATE, R.JointState, queue_size=1, arm=ARM)
        q0 = np.asarray(js.recv(timeout_s=15.0).position)
        before = _received(watch)
        target = R.JointTarget(command_id=4242, position=list(q0 + 0.3))
        traj = R.JointTrajectory(command_id=4243)
        traj.points.add(position=list(q0), time_from_start_s=0.0)
        traj.points.add(position=list(q0 + 0.3), time_from_start_s=2.0)
        for _ in range(5):
            intruder.publisher(keys.JOINT_TARGET, R.JointTarget, arm=ARM).put(target)
            intruder.publisher(keys.JOINT_TRAJECTORY, R.JointTrajectory, arm=ARM).put(traj)
            intruder.publisher(keys.GRIPPER_COMMAND, R.GripperCommand, arm=ARM).put(
                R.GripperCommand(command_id=4244, mode=R.GripperCommand.MOVE, width=0.01, speed=0.1))
            intruder.session.put(keys.JOINT_TARGET.expr(tb.cell, arm=ARM), target.SerializeToString())  # raw, too
            time.sleep(0.1)
        time.sleep(2.5)   # two status periods of the bridge
        after = _received(watch)
        q1 = np.asarray(js.recv(timeout_s=15.0).position)
    assert after == before, f"the bridge received {after - before} commands from {identity}"
    assert float(np.max(np.abs(q1 - q0))) < 1e-3, "the arm moved"


def test_the_strategy_cannot_read_truth_but_the_referee_can(secure: tuple[TestBus, Proc]) -> None:
    tb, _ = secure
    with Node("strategy-blue", tb.config("strategy-blue")) as strat, Node("referee", tb.config("referee")) as ref:
        s_truth = strat.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=4)
        s_state = strat.subscribe(keys.JOINT_STATE, R.JointState, queue_size=4, arm=ARM)
        r_truth = ref.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=4)
        raw: list[str] = []
        strat.session.declare_subscriber(f"pickbus/{tb.cell}/sim/**", lambda s: raw.append(str(s.key_expr)))
        r_truth.recv(timeout_s=20.0)       # truth flows (10 Hz) ...
        s_state.recv(timeout_s=20.0)       # ... and the strategy reads its arm
        time.sleep(1.5)
        got = r_truth.received
    assert got >= 5
    assert s_truth.received == 0 and not raw, "the strategy's identity read sim/truth"


def test_the_operator_and_the_referee_start_a_match_but_the_strategy_cannot(secure: tuple[TestBus, Proc]) -> None:
    """``pickbus match-start`` runs as the operator (its ACL: publish and read ``match/start``), the
    referee's MatchStart arrives too; the strategy's identity cannot forge one (it would change the
    time every service thinks is left)."""
    tb, _ = secure
    with Node("perception-blue", tb.config("perception-blue")) as watch, \
            Node("strategy-blue", tb.config("strategy-blue")) as strat:
        seen = watch.subscribe(keys.MATCH_START, match_pb2.MatchStart, queue_size=64)
        time.sleep(0.5)
        forged = strat.publisher(keys.MATCH_START, match_pb2.MatchStart)
        for _ in range(3):
            forged.put(start_message(1, 9999.0, "strategy-blue"))
        p = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "match-start", "--duration", "2", "--by",
                            "operator"], env=tb.env(), capture_output=True, text=True, timeout=180)
        assert p.returncode == 0, p.stderr[-3000:]
        with Node("referee", tb.config("referee")) as ref:
            time.sleep(0.5)
            ref.publisher(keys.MATCH_START, match_pb2.MatchStart).put(start_message(2, 240.0, "referee"))
            time.sleep(1.0)
        got = seen.drain()
    by = {m.started_by for m in got}
    assert by == {"operator", "referee"}, by
    assert all(m.duration_s in (2.0, 240.0) for m in got)


@pytest.mark.slow
def test_a_match_under_secure_scores_as_without_it(typical_static_match: MatchRun, tmp_path: Path) -> None:
    """The session's plain match (static, seed 2, typical realism: tests/conftest.py) run again under
    ``secure`` with the same arguments: every service authenticated and under the ACL."""
    plain = typical_static_match.result
    secrets = tmp_path / "secrets"
    make_secrets(secrets, match_cell(int(plain["seed"])))  # the ACL of the match's own cell
    sec = run_match(typical_static_match.args, env={**plain_env(), "PICKBUS_SECRETS": str(secrets)})
    assert "error" not in plain and "error" not in sec, (plain, sec)
    # 90 s: the static strategy has stacked all four by ~65 s (sim time) and parked, so the result
    # does not hang on where the end falls in a placement (a 45 s cut gave 3 blocks vs 2 once, under load)
    assert plain["static_stacked"] == sec["static_stacked"] == 4, (plain, sec)
    assert float(sec["score"]) == pytest.approx(float(plain["score"]), rel=0.005), (plain, sec)
