"""``pickbus bench security``: what the ``secure`` profile refuses, and what it costs.

Two routers in the same run, one plain and one ``secure`` (user/password + mutual TLS + the ACL
generated from the key table, secrets in a temp folder), then:

- ``attempts``: unauthorised connections (no credentials, a wrong password, a certificate from
  another CA, TLS without a password), puts (identities without the rule on the command keys of an
  arm: kinematics, perception-blue, view, strategy-red on blue), reads (strategy-blue, perception-blue,
  view and gripper subscribing to ``sim/truth`` while the sim's identity publishes it) and queries
  (strategy-red asking blue's lease, view asking for a plan), by kind; ``unauthorised_accepted``:
  how many of them got through (connections opened, samples or replies delivered; target 0);
- ``authorised_delivered``: the control, the same put and read by identities with the rule;
- ``rtt_p50_us_plain`` / ``rtt_p50_us_secure`` and ``rtt_ratio_secure``: a typed round trip (a
  JointState out and back through an echo node) on each router, batches alternating so both see the
  same load (goal <= 1.15); ``rtt_ratio_acl_only``: a third router with user/password and the ACL but
  no TLS, to tell the ACL's cost from the encryption's;
- ``match_stacked_plain`` / ``_secure``: [static, dynamic, toppled] of each match;
- ``match_score_plain`` / ``match_score_secure``: ``pickbus match`` on the same seed without and with
  ``PICKBUS_SECRETS`` (``--match-duration 0`` skips it).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusError, PickbusError
from pickbus.security import make_secrets
from pickbus.testing.security import TestBus
from pickbus.v1 import robot_pb2 as R, sim_pb2

HELP = "Unauthorised attempts refused by the secure profile, its round-trip cost, and a match with and without it."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="(the JSON line is always printed last)")
    parser.add_argument("--pings", type=int, default=1000, help="typed round trips per router")
    parser.add_argument("--repeat", type=int, default=3, help="tries of each unauthorised put, read and query")
    parser.add_argument("--seed", type=int, default=0, help="the match seed (both matches)")
    parser.add_argument("--strategy", default="predictive", help="the match strategy")
    parser.add_argument("--match-duration", type=float, default=240.0, help="sim seconds a match; 0 = no match")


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


def _rtt(buses: dict[str, TestBus], pings: int) -> dict[str, float]:
    pairs: dict[str, tuple[Node, Node, Any, threading.Event]] = {}

    def echo_to(p: Any) -> Callable[[R.JointState], None]:
        return lambda m: None if p.put(m) else None

    def flag(e: threading.Event) -> Callable[[R.JointState], None]:
        return lambda m: e.set()

    for name, tb in buses.items():
        echo = Node("tests", tb.config("tests"), clock=False, liveliness=False)
        client = Node("tests", tb.config("tests"), clock=False, liveliness=False)
        pong = echo.publisher(keys.JOINT_STATE, R.JointState, arm="blue")
        echo.subscribe(keys.JOINT_STATE, R.JointState, echo_to(pong), arm="red")
        rx = threading.Event()
        client.subscribe(keys.JOINT_STATE, R.JointState, flag(rx), arm="blue")
        ping = client.publisher(keys.JOINT_STATE, R.JointState, arm="red")
        pairs[name] = (echo, client, ping, rx)
    time.sleep(1.0)
    msg = R.JointState(position=[0.1] * 7, velocity=[0.0] * 7)
    times: dict[str, list[float]] = {k: [] for k in pairs}
    try:
        def one(name: str) -> float:
            _, _, ping, rx = pairs[name]
            rx.clear()
            t0 = time.perf_counter()
            ping.put(msg)
            if not rx.wait(2.0):
                raise PickbusError(f"{name} ping lost")
            return time.perf_counter() - t0

        for name in pairs:   # warm-up
            for _ in range(50):
                one(name)
        batch = 50
        for _ in range(max(1, pings // batch)):
            for name in pairs:
                times[name] += [one(name) for _ in range(batch)]
    finally:
        for echo, client, _, _ in pairs.values():
            client.close()
            echo.close()
    p50 = {k: float(np.percentile(np.asarray(v), 50)) * 1e6 for k, v in times.items()}
    p99 = {k: float(np.percentile(np.asarray(v), 99)) * 1e6 for k, v in times.items()}
    out = {f"rtt_p50_us_{k}": round(v, 1) for k, v in p50.items()}
    out.update({f"rtt_p99_us_{k}": round(v, 1) for k, v in p99.items()})
    out["rtt_ratio_secure"] = round(p50["secure"] / p50["plain"], 3)
    if "acl_only" in p50:
        out["rtt_ratio_acl_only"] = round(p50["acl_only"] / p50["plain"], 3)
    return out


def _match(args: argparse.Namespace, secrets: Path | None) -> dict[str, Any]:
    env = {k: v for k, v in os.environ.items() if k not in ("PICKBUS_SECRETS", "PICKBUS_IDENTITY")}
    if secrets is not None:
        make_secrets(secrets, f"match{args.seed}")
        env["PICKBUS_SECRETS"] = str(secrets)
    p = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "match", "--seed", str(args.seed), "--strategy",
                        args.strategy, "--duration", str(args.match_duration)], env=env, capture_output=True,
                       text=True)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        return {"error": (p.stderr or p.stdout)[-500:]}
    r: dict[str, Any] = json.loads(lines[-1])
    return r


def run(args: argparse.Namespace) -> int:
    with tempfile.TemporaryDirectory(prefix="pickbus-bench-security-") as td:
        tmp = Path(td)
        with TestBus(tmp / "plain", cell="benchsec", secure=False) as plain, \
                TestBus(tmp / "secure", cell="benchsec", secure=True) as secure, \
                TestBus(tmp / "acl", cell="benchsec", secure=True, tls=False) as acl_only:
            attempts = _connections(secure, tmp)
            attempts.update(_puts_reads_queries(secure, args.repeat))
            rtt = _rtt({"plain": plain, "secure": secure, "acl_only": acl_only}, args.pings)
        controls = {k: attempts.pop(k) for k in list(attempts) if k.startswith("control_")}
        result: dict[str, Any] = {
            "attempts": {k: v[0] for k, v in attempts.items()},
            "accepted": {k: v[1] for k, v in attempts.items()},
            "unauthorised_accepted": sum(v[1] for v in attempts.values()),
            # the same paths for identities with the rule: delivered, so the zeros above are the ACL's
            "authorised_delivered": {k[len("control_"):]: f"{v[1]}/{v[0]}" for k, v in controls.items()},
            **rtt,
            "load_1min": round(os.getloadavg()[0], 2),
        }
        if args.match_duration > 0:
            mp = _match(args, None)
            ms = _match(args, tmp / "match-secrets")
            result.update(match_seed=args.seed, match_strategy=args.strategy, match_duration_s=args.match_duration,
                          match_score_plain=mp.get("score"), match_score_secure=ms.get("score"),
                          match_wall_s_plain=mp.get("wall_time_s"), match_wall_s_secure=ms.get("wall_time_s"))
            for name, m in (("plain", mp), ("secure", ms)):
                result[f"match_stacked_{name}"] = [m.get("static_stacked"), m.get("dynamic_stacked"), m.get("toppled")]
            for name, m in (("plain", mp), ("secure", ms)):
                if "error" in m:
                    result[f"match_error_{name}"] = m["error"]
    print(json.dumps(result))
    return 0 if result["unauthorised_accepted"] == 0 else 1
