"""``pickbus bench gateway``: the libfranka gateway against franky-sim (the real protocol, offline).

Starts a router, franky-sim (its own venv: ``make franky-sim``) and ``pickbus gateway --model fr3``,
then over the bus: ``connect_s`` (the gateway's connect to the robot, its ``connect_ms`` counter),
``cmd_to_motion_ms_p50`` / ``_p99`` (a joint target put on the bus to the first joint state that
differs from the one before it, wall ms), ``tracking_err_rms_mrad`` / ``_max_mrad`` (measured minus
commanded joint position along a 2 s trajectory), ``missed_cycles_per_10k`` (the robot's late
periods over all control cycles), and a recorded sim match replayed onto the gateway
(:mod:`pickbus.testing.replay`: ``replay_commands_accepted`` of ``replay_commands``, what the
sim accepted and the gateway refused with its reasons, motions completed and what became of every
accepted motion that did not arrive, ``replay_relayed_lease`` (commands the player sent under its
own lease instead of the recorded one), the replay's tracking error; ``--replay FILE.mcap``, else
a 60 s static match is recorded first). Beside it, unless
``--no-traffic``, a match's worth of bus traffic (one arm's sim streams: 500 Hz joint state, 30 Hz
800x448 RGB8 camera, clock, truth) in another cell through the same router, from its own process.

The first command of a gateway's session is timed apart (``cmd_to_motion_first_ms``, not in the
percentiles): it pays one-time costs on the bus (its result and the joint states behind it came
15-20 ms late here while the gateway had put the result within 1 ms and its control process had
moved the reference within 2.5 ms of the put; traced with stamps in the gateway), the same for every
client's first command on a fresh route, not the gateway's path; the percentiles are over the
``--moves`` after it.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node, Subscriber
from pickbus.testing.arm_client import ArmClient
from pickbus.testing.franky import FRANKY_SIM, fresh_status, gateway_spec, peer_rtf, start_franky_sim, start_gateway
from pickbus.testing.match_runner import MatchRunner
from pickbus.testing.procs import Proc, proc_env, start_proc
from pickbus.testing.replay import compare, read_recording
from pickbus.testing.replay import replay as run_replay
from pickbus.v1 import common_pb2, robot_pb2

HELP = "libfranka gateway against franky-sim: connect time, command-to-motion latency, tracking, missed cycles."
R = robot_pb2
ARM = "blue"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--moves", type=int, default=100,
                        help="joint targets timed for cmd_to_motion (p99 of fewer than 100 is the maximum)")
    parser.add_argument("--replay", type=Path, default=None,
                        help="a sim match's MCAP to replay onto the gateway (default: record a 60 s static match)")
    parser.add_argument("--no-replay", action="store_true", help="skip the replay")
    parser.add_argument("--no-realign", dest="realign", action="store_false",
                        help="replay the recording in one piece, as recorded: no realignment after the recorded "
                             "stops of guarded moves (whose end the sim's blocks decided; see pickbus.testing.replay)")
    parser.add_argument("--no-lease", dest="lease", action="store_false",
                        help="replay the recorded leases (pickbus play --no-lease): the gateway refuses them as not "
                             "from its run; by default the player takes the arm's lease and relays it")
    parser.add_argument("--replay-rate", type=float, default=0.0,
                        help="pickbus play --rate of the replay (0 = auto: 0.8 x the peer's measured real-time "
                             "factor, its control cycles per wall second / 1000; franky-sim runs slower than real "
                             "time on a loaded machine)")
    parser.add_argument("--after-arrivals", action="store_true",
                        help="pickbus play --after-arrivals: each replayed motion waits for the previous one's end "
                             "on the gateway (then the recorded delay), so the auto rate is the peer's factor "
                             "itself, without the 0.8 margin")
    parser.add_argument("--no-replay-panda", dest="replay_panda", action="store_false",
                        help="skip the second replay through a gateway configured as a Panda (the sim's limits)")
    parser.add_argument("--control", default="thread,process",
                        help="gateway --control modes measured in turn, the last one also replays (default %(default)s)")
    parser.add_argument("--no-traffic", action="store_true", help="no match traffic beside the gateway")


def traffic_main() -> None:
    """The traffic process: one arm's sim streams on ``$PICKBUS_CELL`` until killed."""
    from pickbus.testing.traffic import SimTraffic

    with Node("bench-traffic", BusConfig.from_env()) as node:
        SimTraffic(node, arms=("blue",)).run(24 * 3600.0)


def _record_match(out: Path) -> Path:
    """A 60 s static match of seed 0, recorded (the replay's input)."""
    path = out / "match.mcap"
    r = MatchRunner(timeout_s=1800.0).run(["match", "--seed", "0", "--strategy", "static", "--duration", "60",
                                           "--speed", "max", "--record", str(path), "--logs", str(out / "logs")])
    if r.returncode != 0 or not path.exists():
        raise RuntimeError(f"recording the match failed:\n{r.stderr[-3000:]}")
    return path


def _cmd_to_motion(cl: ArmClient, moves: int) -> list[float]:
    """Wall ms from a target's put to the first joint state that moved (one move at a time);
    ``moves + 1`` of them, the first one of the session first in the list (see :func:`run`)."""
    out = []
    q0 = cl.q()
    for i in range(moves + 1):
        before = np.asarray(cl.js.wait_latest(5.0).position)
        goal = q0 + np.array([0.05 if i % 2 == 0 else 0.0, 0, 0, 0, 0, 0, 0])
        cid = cl.new_id()
        cl.js.drain()
        t0 = time.monotonic()
        cl.pub_target.put(R.JointTarget(command_id=cid, position=list(goal)))
        while time.monotonic() - t0 < 10.0:
            js = cl.js.recv(timeout_s=5.0)
            if np.max(np.abs(np.asarray(js.position) - before)) > 1e-5:
                out.append(1e3 * (time.monotonic() - t0))
                break
        cl.ms.wait_latest(60.0, lambda m: m.command_id == cid and m.phase == R.MotionState.ARRIVED)
    return out


def _tracking(cl: ArmClient) -> np.ndarray:
    q0 = cl.q()
    traj = R.JointTrajectory(command_id=cl.new_id())
    n = 200
    for i in range(n + 1):
        ramp = 0.5 * (1.0 - np.cos(np.pi * i / n))
        traj.points.add(position=list(q0 + np.array([0.4, 0, 0, 0.3, 0, 0, 0]) * ramp), time_from_start_s=2.0 * i / n)
    cl.pub_traj.put(traj)
    if not cl.result(traj.command_id).accepted:
        raise RuntimeError("the bench trajectory was refused")
    errs = []
    while True:
        js = cl.js.recv(timeout_s=5.0)
        errs.append(np.max(np.abs(np.asarray(js.position) - np.asarray(js.position_cmd))))
        m = cl.ms.wait_latest(5.0)
        if m.command_id == traj.command_id and m.phase == R.MotionState.ARRIVED:
            return np.asarray(errs)


def _counters(svc: Subscriber[common_pb2.ServiceStatus], pid: int) -> dict[str, int]:
    """The gateway's counters from a status published after now."""
    return {x.name: x.value for x in fresh_status(svc, pid).counters}


def run(args: argparse.Namespace) -> int:
    if not FRANKY_SIM.exists():
        print(f"franky-sim not installed at {FRANKY_SIM}: make franky-sim", file=sys.stderr)
        return 2
    tmp = Path(tempfile.mkdtemp(prefix="pickbus-bench-gateway-"))
    rec_path = None if args.no_replay else (args.replay or _record_match(tmp))
    load0 = os.getloadavg()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    procs: list[Proc] = [start_proc("router", [sys.executable, "-m", "pickbus.cli.main", "router", "--listen",
                                               endpoint])]
    try:
        procs.append(start_franky_sim())
        bus = BusConfig(cell="benchgw", connect=(endpoint,))
        if not args.no_traffic:
            procs.append(start_proc("traffic", [sys.executable, "-c", "from pickbus.bench.gateway import "
                                                "traffic_main; traffic_main()"],
                                    env=proc_env(BusConfig(cell="benchgw-traffic", connect=(endpoint,)))))
        modes = [m.strip() for m in args.control.split(",") if m.strip()]
        by_control: dict[str, dict[str, object]] = {}
        with Node("bench-gateway", bus) as node:
            cl = ArmClient(node, ARM, truth=False)
            svc = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service="gateway")
            gw: Proc | None = None
            for mode in modes:   # the same measurements with the loop in a thread, then in its own process
                if gw is not None:
                    gw.stop()   # franky-sim takes one client
                gw = start_gateway(bus, "fr3", mode)
                procs.append(gw)
                pid = gw.popen.pid
                svc.wait_latest(90.0, lambda m: m.pid == pid and m.phase == "running")
                c0 = _counters(svc, pid)
                first, *rest = _cmd_to_motion(cl, args.moves)
                lat = np.asarray(rest)
                err = _tracking(cl)
                c1 = _counters(svc, pid)
                cycles = c1.get("cycles", 0) - c0.get("cycles", 0)
                by_control[mode] = {
                    "connect_s": round(c1.get("connect_ms", 0) / 1e3, 3),
                    "missed_cycles_per_10k": round(1e4 * (c1.get("missed_cycles", 0) - c0.get("missed_cycles", 0))
                                                   / max(cycles, 1), 2),
                    "cycles": cycles,
                    "cmd_to_motion_ms_p50": round(float(np.percentile(lat, 50)), 2),
                    "cmd_to_motion_ms_p99": round(float(np.percentile(lat, 99)), 2),
                    "cmd_to_motion_ms_max": round(float(lat.max()), 2),
                    "cmd_to_motion_first_ms": round(first, 2),
                    "tracking_err_rms_mrad": round(1e3 * float(np.sqrt(np.mean(err ** 2))), 2),
                    "tracking_err_max_mrad": round(1e3 * float(err.max()), 2),
                    "moves": len(lat),
                    "load_avg_1m": round(os.getloadavg()[0], 2),
                }
            replay: dict[str, object] = {}
            if rec_path is not None and gw is not None:
                rec = read_recording(rec_path, ARM)
                rtf = peer_rtf(svc, gw.popen.pid)
                margin = 1.0 if args.after_arrivals else 0.8
                rate = args.replay_rate or round(min(1.0, margin * rtf), 3)
                replay = compare(rec, run_replay(rec_path, rec, bus, node, cl, ARM, rate, gateway_spec("fr3"),
                                                 args.realign, lease=args.lease, after_arrivals=args.after_arrivals),
                                 gateway_spec("fr3"))
                replay.update(replay_file=str(rec_path), replay_rate=rate, replay_peer_rtf=round(rtf, 3),
                              replay_realign=args.realign, replay_after_arrivals=args.after_arrivals)
                if args.replay_panda:
                    gw.stop()   # the same peer behind a gateway configured as a Panda (the sim's limits)
                    gw = start_gateway(bus, "panda", modes[-1])
                    procs.append(gw)
                    pid = gw.popen.pid
                    svc.wait_latest(90.0, lambda m: m.pid == pid and m.phase == "running")
                    rtf = peer_rtf(svc, pid)
                    rate = args.replay_rate or round(min(1.0, margin * rtf), 3)
                    pd = compare(rec, run_replay(rec_path, rec, bus, node, cl, ARM, rate, gateway_spec("panda"),
                                                 args.realign, lease=args.lease, after_arrivals=args.after_arrivals),
                                 gateway_spec("panda"))
                    pd.update(replay_rate=rate, replay_peer_rtf=round(rtf, 3))
                    replay["replay_panda_limits"] = {k.removeprefix("replay_"): v for k, v in pd.items()}
    finally:
        for p in reversed(procs):
            p.stop()
    main = by_control[modes[-1]]
    res: dict[str, object] = {**main, "control": modes[-1], "traffic_beside": not args.no_traffic,
                              "load_avg_1m_start_end": [round(load0[0], 2), round(os.getloadavg()[0], 2)]}
    if len(modes) > 1:
        a, b = by_control[modes[0]], by_control[modes[-1]]
        res["by_control"] = by_control
        for k in ("missed_cycles_per_10k", "cmd_to_motion_ms_p99", "cmd_to_motion_ms_p50"):
            va, vb = float(a[k]), float(b[k])   # type: ignore[arg-type]
            res[f"{k}_ratio_{modes[0]}_vs_{modes[-1]}"] = round(va / vb, 2) if vb > 0 else None
    res.update(replay)
    for k, v in res.items():
        print(f"{k}: {v}")
    if args.json:
        print(json.dumps(res))
    return 0
