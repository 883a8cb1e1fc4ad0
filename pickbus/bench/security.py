"""``pickbus bench security``: what the ``secure`` profile refuses, and what it costs.

Parts (``--parts``, default all; ``--merge FILE`` runs them one at a time into one result):

- ``attempts`` (a ``secure`` router: user/password + mutual TLS + the ACL generated from the key
  table, secrets in a temp folder): unauthorised connections (no credentials, a wrong password, a
  certificate from another CA, TLS without a password), puts (identities without the rule on the
  command keys of an arm: kinematics, perception-blue, view, strategy-red on blue), reads
  (strategy-blue, perception-blue, view and gripper subscribing to ``sim/truth`` while the sim's
  identity publishes it) and queries (strategy-red asking blue's lease, view asking red's), by kind;
  ``unauthorised_accepted``: how many got through (connections opened, samples or replies
  delivered; target 0); ``authorised_delivered``: the control, the same put and read by identities
  with the rule.
- ``rtt``: four routers in the same run, :data:`RTT_VARIANTS` (plain, ``acl_only``: user/password +
  ACL over TCP, ``tls_only``: mutual TLS alone, ``secure``: all three). On each, the command path's
  typed round trip: ``strategy-blue`` puts a JointTarget on ``robot/blue/joint_target``, an echo
  process with the ``sim`` identity answers with a JointState on ``robot/blue/joint_state`` (four
  hops: client -> router -> echo -> router -> client, each a TLS link under ``secure``). 200 trips of
  warm-up per router, then rounds of one batch per router, the order rotating each round, so every
  variant sees the same load. ``rtt_p50_us_<v>`` / ``rtt_p90_us_<v>``, ``rtt_ratio_secure`` (p50
  over plain's p50; goal <= 1.15), ``rtt_ratio_secure_p90``, the same for ``acl_only`` and
  ``tls_only``, and ``rtt_ratio_<v>_rounds_q25_q50_q75``: the spread of the per-round ratio (each
  round's batches ran back to back), with the load average before and after.
- ``match``: ``pickbus match`` on each of ``--seeds`` without and with ``PICKBUS_SECRETS`` (one after
  the other, the same ``--speed`` and ``--pace``); ``match_per_seed`` (score, [static, dynamic,
  toppled], excluded blocks, wall s, load at start and end of each), ``match_score_plain`` /
  ``match_score_secure`` and ``match_stacked_*`` of the first seed both played,
  ``match_same_score_seeds``.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusError, PickbusError
from pickbus.security import make_secrets
from pickbus.testing.match_runner import MatchRunner, NoJsonResult
from pickbus.testing.procs import plain_env, start_proc
from pickbus.testing.security import TestBus
from pickbus.v1 import robot_pb2 as R, sim_pb2

HELP = "Unauthorised attempts refused by the secure profile, its round-trip cost, and a match with and without it."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="(the JSON line is always printed last)")
    parser.add_argument("--parts", default="attempts,rtt,match",
                        help="what to run, comma-separated: attempts, rtt, match (default all)")
    parser.add_argument("--pings", type=int, default=4000, help="typed round trips per router variant")
    parser.add_argument("--batch", type=int, default=50, help="round trips per batch (variants alternate by batch)")
    parser.add_argument("--repeat", type=int, default=3, help="tries of each unauthorised put, read and query")
    parser.add_argument("--seeds", default="0", help="match seeds, comma-separated (every config plays each)")
    parser.add_argument("--match-configs", default="plain,secure", help="which matches: plain, secure or both")
    parser.add_argument("--strategy", default="predictive", help="the match strategy")
    parser.add_argument("--match-duration", type=float, default=240.0, help="sim seconds a match; 0 = no match")
    parser.add_argument("--speed", default="max", help="the matches' sim pacing (pickbus match --speed), the same "
                                                       "for both configs")
    parser.add_argument("--pace", default="perception", choices=("none", "perception"),
                        help="pickbus match --pace, the same for both configs")
    parser.add_argument("--merge", default="", metavar="FILE",
                        help="read FILE's earlier result, update it with this run's parts, write it back "
                             "(run the parts one at a time)")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)   # the round trip's echo process


def _opens(cfg: BusConfig) -> bool:
    try:
        with Node("tests", cfg, clock=False, liveliness=False):
            return True
    except BusError:
        return False


def _connections(tb: TestBus, tmp: Path) -> dict[str, tuple[int, int]]:
    good = tb.config("tests").for_identity("tests")
    other = tmp / "other-ca"
    make_secrets(other, tb.cell, ["tests"])
    base = BusConfig(cell=tb.cell, connect=(tb.endpoint,), secrets="")
    with_tls = dataclasses.replace(base, tls_ca=good.tls_ca, tls_cert=good.tls_cert, tls_key=good.tls_key)
    tries = {
        "no_credentials": base,
        "wrong_password": dataclasses.replace(with_tls, user="tests", password="wrong"),
        "foreign_ca_certificate": BusConfig(cell=tb.cell, connect=(tb.endpoint,), secrets="", user="tests",
                                            password=good.password, tls_ca=good.tls_ca,
                                            tls_cert=str(other / "tests" / "cert.pem"),
                                            tls_key=str(other / "tests" / "key.pem")),
        "tls_without_password": with_tls,
    }
    with concurrent.futures.ThreadPoolExecutor(len(tries)) as pool:
        opened = dict(zip(tries, pool.map(_opens, tries.values())))
    return {k: (1, int(v)) for k, v in opened.items()}


def _puts_reads_queries(tb: TestBus, repeat: int) -> dict[str, tuple[int, int]]:
    cell = tb.cell
    out: dict[str, tuple[int, int]] = {}
    with Node("sim", tb.config("sim"), clock=False) as sim:
        got: list[str] = []
        for row in (keys.JOINT_TARGET, keys.JOINT_TRAJECTORY, keys.GRIPPER_COMMAND, keys.STOP):
            sim.session.declare_subscriber(row.expr(cell, arm="*"), lambda s: got.append(str(s.key_expr)))
        sim.session.declare_queryable(keys.LEASE.expr(cell, arm="*"), lambda q: q.reply(q.key_expr, b"x"))
        truth = sim.publisher(keys.SIM_TRUTH, sim_pb2.SimTruth)
        time.sleep(0.5)
        n_put = 0
        for who in ("kinematics", "perception-blue", "view", "strategy-red"):
            with Node(who, tb.config(who), clock=False) as n:
                for row in (keys.JOINT_TARGET, keys.JOINT_TRAJECTORY, keys.GRIPPER_COMMAND):
                    for _ in range(repeat):
                        n.session.put(row.expr(cell, arm="blue"), b"\x08\x01")
                        n_put += 1
                time.sleep(0.5)
        out["put_command"] = (n_put, len(got))
        with Node("strategy-blue", tb.config("strategy-blue"), clock=False) as n:   # the control: authorised
            before = len(got)
            for _ in range(repeat):
                n.session.put(keys.JOINT_TARGET.expr(cell, arm="blue"), b"\x08\x01")
            time.sleep(0.5)
            out["control_authorised_put"] = (repeat, len(got) - before)
        readers = [Node(w, tb.config(w), clock=False) for w in ("strategy-blue", "perception-blue", "view", "gripper")]
        try:
            seen: list[str] = []
            for r in readers:
                r.session.declare_subscriber(keys.SIM_TRUTH.expr(cell), lambda s: seen.append(str(s.key_expr)))
                r.session.declare_subscriber(keys.cell_keys(cell), lambda s: seen.append(str(s.key_expr)))
            time.sleep(0.5)
            for _ in range(repeat):
                truth.put(sim_pb2.SimTruth())
            time.sleep(0.5)
            out["read_truth"] = (len(readers) * repeat, len(seen))
            with Node("referee", tb.config("referee"), clock=False) as ref:   # the control: authorised
                ok: list[str] = []
                ref.session.declare_subscriber(keys.SIM_TRUTH.expr(cell), lambda s: ok.append(str(s.key_expr)))
                time.sleep(0.5)
                for _ in range(repeat):
                    truth.put(sim_pb2.SimTruth())
                time.sleep(0.5)
                out["control_authorised_read"] = (repeat, len(ok))
        finally:
            for r in readers:
                r.close()
        replies = 0
        n_q = 0
        for who, key in (("strategy-red", keys.LEASE.expr(cell, arm="blue")), ("view", keys.LEASE.expr(cell, arm="red"))):
            with Node(who, tb.config(who), clock=False) as n:
                for _ in range(repeat):
                    n_q += 1
                    replies += sum(1 for r in n.session.get(key, timeout=1.0) if r.ok is not None)
        out["query_lease"] = (n_q, replies)
    return out


#: The round-trip variants: (TestBus keyword arguments or None for plain). ``acl_only``: user/password
#: and the ACL over TCP; ``tls_only``: mutual TLS, no user/password, no ACL; ``secure``: all three.
RTT_VARIANTS: dict[str, dict[str, bool] | None] = {
    "plain": None,
    "acl_only": {"tls": False},
    "tls_only": {"usrpwd": False, "acl": False},
    "secure": {},
}


def echo_main() -> int:
    """The echo of the round trip, a process of its own like the sim it stands for: authenticates as
    ``sim`` (``PICKBUS_SECRETS``, router and cell from the environment), answers every JointTarget on
    ``robot/blue/joint_target`` with a JointState on ``robot/blue/joint_state`` (``position[0]``: the
    command id), until SIGTERM."""
    import signal

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Node("sim", BusConfig.from_env(), clock=False, liveliness=False) as node:
        pong = node.publisher(keys.JOINT_STATE, R.JointState, arm="blue")

        def answer(m: R.JointTarget) -> None:
            pong.put(R.JointState(position=[float(m.command_id), *m.position[1:]], velocity=[0.0] * 7))

        node.subscribe(keys.JOINT_TARGET, R.JointTarget, answer, arm="blue")
        stop.wait()
    return 0


class _Pinger:
    """strategy-blue's side of the round trip on one bus: a JointTarget out (the command path's key,
    QoS and ACL rules), the echo's JointState back; :meth:`one` times one trip (wall s)."""

    def __init__(self, tb: TestBus) -> None:
        self.echo = start_proc("bench-security-echo", [sys.executable, "-m", "pickbus.bench.security", "--echo"],
                               env=tb.env())
        self.node = Node("strategy-blue", tb.config("strategy-blue"), clock=False, liveliness=False)
        self._want = 0
        self._got = threading.Event()
        self.node.subscribe(keys.JOINT_STATE, R.JointState, self._on, arm="blue")
        self._ping = self.node.publisher(keys.JOINT_TARGET, R.JointTarget, arm="blue")
        self._msg = R.JointTarget(position=[0.1] * 7, velocity_scale=1.0, lease="0" * 24)
        self._n = 0

    def _on(self, m: R.JointState) -> None:
        if m.position and int(m.position[0]) == self._want:
            self._got.set()

    def one(self, timeout_s: float = 2.0) -> float | None:
        self._n += 1
        self._want = self._n
        self._got.clear()
        self._msg.command_id = self._n
        self._msg.position[0] = float(self._n)
        self._msg.header.stamp_ns = 0
        t0 = time.perf_counter()
        self._ping.put(self._msg)
        if not self._got.wait(timeout_s):
            return None
        return time.perf_counter() - t0

    def ready(self, timeout_s: float = 60.0) -> None:
        deadline = time.monotonic() + timeout_s
        while self.one(0.5) is None:
            if time.monotonic() > deadline or not self.echo.alive():
                raise PickbusError(f"the round-trip echo does not answer: {self.echo.log()[-1000:]}")

    def close(self) -> None:
        self.node.close()
        self.echo.stop()


def _pct(v: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(v), q))


def _rtt(buses: dict[str, TestBus], pings: int, batch: int = 50, warmup: int = 200) -> dict[str, Any]:
    """Typed round trips on every bus, in rounds: each round one batch of ``batch`` on every bus, the
    order rotating from round to round, so all variants see the same load (the machine's load drifts
    over seconds, a batch takes ~50 ms). ``warmup`` trips per bus first (not counted)."""
    pingers: dict[str, _Pinger] = {}
    load0 = os.getloadavg()
    try:
        for name, tb in buses.items():
            pingers[name] = _Pinger(tb)
        for p in pingers.values():
            p.ready()
        names = list(pingers)
        times: dict[str, list[float]] = {k: [] for k in names}
        rounds: dict[str, list[float]] = {k: [] for k in names}   # each round's batch median
        lost = dict.fromkeys(names, 0)
        for name in names:
            for _ in range(warmup):
                pingers[name].one()
        for i in range(max(1, pings // batch)):
            for name in names[i % len(names):] + names[:i % len(names)]:
                got = [pingers[name].one() for _ in range(batch)]
                ok = [t for t in got if t is not None]
                lost[name] += len(got) - len(ok)
                times[name] += ok
                if ok:
                    rounds[name].append(_pct(ok, 50))
    finally:
        for p in pingers.values():
            p.close()
    load1 = os.getloadavg()
    if any(lost.values()):
        raise PickbusError(f"round trips lost: {lost}")
    out: dict[str, Any] = {"rtt_pings": len(times["plain"]), "rtt_batch": batch, "rtt_warmup": warmup,
                           "rtt_load_before": [round(x, 2) for x in load0], "rtt_load_after": [round(x, 2) for x in load1]}
    for k, v in times.items():
        out[f"rtt_p50_us_{k}"] = round(_pct(v, 50) * 1e6, 1)
        out[f"rtt_p90_us_{k}"] = round(_pct(v, 90) * 1e6, 1)
    for k in names:
        if k == "plain":
            continue
        suffix = "secure" if k == "secure" else k
        out[f"rtt_ratio_{suffix}"] = round(_pct(times[k], 50) / _pct(times["plain"], 50), 3)
        out[f"rtt_ratio_{suffix}_p90"] = round(_pct(times[k], 90) / _pct(times["plain"], 90), 3)
        per_round = [a / b for a, b in zip(rounds[k], rounds["plain"])]
        # the spread of the ratio over the rounds (each round: both batches under the same load)
        out[f"rtt_ratio_{suffix}_rounds_q25_q50_q75"] = [round(_pct(per_round, q), 3) for q in (25, 50, 75)]
    return out


MATCH_CONFIGS = ("plain", "secure")


def _match(args: argparse.Namespace, seed: int, secrets: Path | None) -> dict[str, Any]:
    """``pickbus match`` on ``seed`` (with ``secrets``: under ``secure``); its result, trimmed."""
    env = plain_env()
    if secrets is not None:
        make_secrets(secrets, f"match{seed}")
        env["PICKBUS_SECRETS"] = str(secrets)
    load0 = os.getloadavg()[0]
    try:
        r = MatchRunner(env, timeout_s=300.0 + args.match_duration * 30.0).match(
            ["--seed", str(seed), "--strategy", args.strategy, "--duration", str(args.match_duration),
             "--speed", args.speed, "--pace", args.pace])
    except NoJsonResult as exc:
        return {"error": str(exc)[-500:]}
    load1 = os.getloadavg()[0]
    if "error" in r:
        return {"error": r["error"], "logs": r.get("logs")}
    return {"score": r.get("score"), "stacked": [r.get("static_stacked"), r.get("dynamic_stacked"), r.get("toppled")],
            "excluded": len(r.get("excluded") or []), "wall_s": r.get("wall_time_s"),
            "load_1min_start_end": [round(load0, 2), round(load1, 2)]}


def _match_summary(per_seed: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The comparison keys from the per-seed results (the first seed with both configs)."""
    out: dict[str, Any] = {"match_per_seed": per_seed}
    both = [s for s, r in per_seed.items() if all(c in r and "score" in r[c] for c in MATCH_CONFIGS)]
    if both:
        s0 = both[0]
        out.update(match_seed=int(s0), **{f"match_score_{c}": per_seed[s0][c]["score"] for c in MATCH_CONFIGS},
                   **{f"match_stacked_{c}": per_seed[s0][c]["stacked"] for c in MATCH_CONFIGS})
        out["match_same_score_seeds"] = f"{sum(1 for s in both if per_seed[s]['plain']['score'] == per_seed[s]['secure']['score'])}/{len(both)}"
    return out


def _attempts(secure: TestBus, tmp: Path, repeat: int) -> dict[str, Any]:
    attempts = _connections(secure, tmp)
    attempts.update(_puts_reads_queries(secure, repeat))
    controls = {k: attempts.pop(k) for k in list(attempts) if k.startswith("control_")}
    return {
        "attempts": {k: v[0] for k, v in attempts.items()},
        "accepted": {k: v[1] for k, v in attempts.items()},
        "unauthorised_accepted": sum(v[1] for v in attempts.values()),
        # the same paths for identities with the rule: delivered, so the zeros above are the ACL's
        "authorised_delivered": {k[len("control_"):]: f"{v[1]}/{v[0]}" for k, v in controls.items()},
    }


def run(args: argparse.Namespace) -> int:
    if args.echo:
        return echo_main()
    parts = {p.strip() for p in args.parts.split(",") if p.strip()}
    if parts - {"attempts", "rtt", "match"}:
        raise SystemExit(f"--parts: attempts, rtt, match (not {', '.join(sorted(parts - {'attempts', 'rtt', 'match'}))})")
    configs = [c.strip() for c in args.match_configs.split(",") if c.strip()]
    if set(configs) - set(MATCH_CONFIGS):
        raise SystemExit("--match-configs: plain, secure")
    result: dict[str, Any] = {}
    if args.merge and Path(args.merge).exists():
        result = json.loads(Path(args.merge).read_text())
    with tempfile.TemporaryDirectory(prefix="pickbus-bench-security-") as td:
        tmp = Path(td)
        if "attempts" in parts:
            with TestBus(tmp / "attempts", cell="benchsec", secure=True) as secure:
                result.update(_attempts(secure, tmp, args.repeat))
        if "rtt" in parts:
            buses: dict[str, TestBus] = {}
            try:
                for name, kw in RTT_VARIANTS.items():
                    o = kw or {}
                    buses[name] = TestBus(tmp / f"rtt-{name}", cell="benchsec", secure=kw is not None,
                                          tls=o.get("tls", True), usrpwd=o.get("usrpwd", True), acl=o.get("acl", True))
                result.update(_rtt(buses, args.pings, args.batch))
            finally:
                for tb in buses.values():
                    tb.close()
        if "match" in parts and args.match_duration > 0:
            per_seed: dict[str, dict[str, Any]] = dict(result.get("match_per_seed") or {})
            for seed in (int(x) for x in args.seeds.split(",") if x.strip()):
                for c in configs:   # each config on the same seed, one after the other
                    m = _match(args, seed, tmp / f"match-secrets-{seed}" if c == "secure" else None)
                    per_seed.setdefault(str(seed), {})[c] = m
                    _progress(f"match seed {seed} {c}: {m}")
            result.update(match_strategy=args.strategy, match_duration_s=args.match_duration, match_speed=args.speed,
                          match_pace=args.pace, **_match_summary(per_seed))
    result["load_1min"] = round(os.getloadavg()[0], 2)
    if args.merge:
        Path(args.merge).write_text(json.dumps(result, indent=1) + "\n")
    print(json.dumps(result))
    return 0 if result.get("unauthorised_accepted", 0) == 0 else 1


def _progress(text: str) -> None:
    print(f"bench security: {text}", file=sys.stderr, flush=True)


if __name__ == "__main__":   # the round trip's echo process (``--echo``)
    _p = argparse.ArgumentParser()
    add_arguments(_p)
    raise SystemExit(run(_p.parse_args()))
