"""``pickbus match``: play one match of the Pick and Place Challenge, every service its own process.

The service graph is ``compose.yaml``'s ``match`` profile (run locally by :mod:`pickbus.launch`):
router, sim-match (the sim with the match wiring compose gives it: start barrier, lease, pacing),
kinematics, gripper, referee, and per team perception-<team> and strategy-<team>; with ``--record``
the recorder too. Progress lines go to
stderr; the last stdout line is one JSON object: score, static_stacked, dynamic_stacked,
sim_time_s, wall_time_s, seed, strategy, team, per-team details and restarts.

Fast finish (default): once every strategy reports phase DONE (parked: nothing left it can do),
the perception services are stopped; the sim then renders no camera nobody watches and plays the
rest of the match (physics, referee) several times faster. The score is the same: it is still
counted at the end of the full match, from the same physics.

Services run under the launcher's supervisor with their compose restart policies: a player that
exits mid-match (a crash) is restarted, reported on stderr and counted in the JSON's
``restarts`` ({service: n}); it does not abort the match. The referee is restarted on a failure
too (it scores from the sim's truth, so a new one carries on); it exits 0 after the final score.
The sim is never restarted (a new sim would be a new match): the sim exiting, or the referee
exiting for good, ends the match, with the final score if it came. SIGTERM stops the match like
Ctrl-C, every service with it.

``pickbus swap SERVICE --set KEY=VALUE`` replaces a service of the running match through the
launcher's control socket (:mod:`pickbus.launch.control`), e.g. ``pickbus swap strategy-blue
--set policy=predictive``; the successor strategy resumes the match from the bus.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pickbus.bus import keys
from pickbus.bus.lockstep import CLOCK_MODES
from pickbus.bus.compute_cost import ComputeCost
from pickbus.errors import ConfigError
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.launch import Stack, interrupt_on_term, load_graph
from pickbus.launch.control import ControlServer
from pickbus.launch.latch import Latch
from pickbus.cli.watch import WatchHooks, Watched, match_video, progress, watch_match
from services.strategy.policies import POLICIES
from pickbus.v1 import common_pb2, match_pb2

HELP = "Play one match (router, sim, kinematics, gripper, perception, strategy, referee) and print a JSON result."

def match_cell(seed: int) -> str:
    """The cell a match on ``seed`` runs in (its keys are ``pickbus/<cell>/...``; the secure
    profile's ACL is made for it)."""
    return f"match{seed}"


#: lockstep: joint state every 5th physics step (100 Hz), what the services consume: each message
#: is decoded by every participant, and a 500 Hz stream was a fifth of a match's CPU
LOCKSTEP_STATE_DECIMATION = 5


def state_decimation(args: argparse.Namespace) -> int:
    """The sim's joint-state decimation: ``--state-decimation``, else 5 under lockstep, 1 in realtime."""
    given = getattr(args, "state_decimation", None)
    if given:
        return int(given)
    return LOCKSTEP_STATE_DECIMATION if getattr(args, "clock", "realtime") == "lockstep" else 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--team", default="blue", choices=keys.ARMS, help="the team whose result is reported")
    parser.add_argument("--strategy", default="predictive", choices=list(POLICIES), help="policy of --team")
    parser.add_argument("--opponent-strategy", default="periodic", choices=list(POLICIES),
                        help="policy of the other team when both play (--teams red,blue)")
    parser.add_argument("--teams", default=None, help="teams on the bus: blue, red or red,blue (default: --team)")
    parser.add_argument("--clock", default="lockstep", choices=CLOCK_MODES,
                        help="lockstep (default): sim time advances only when every participant (compose.yaml's "
                             "PICKBUS_LOCKSTEP_PARTICIPANTS) is done with the present, so the match is a function of "
                             "its seed, code and settings, as fast as the work allows; realtime: --speed/--pace")
    parser.add_argument("--lockstep-grace", type=float, default=5.0,
                        help="lockstep: wall s a silent participant holds the clock before it is dropped")
    add_compute_cost_argument(parser)
    add_camera_demand_argument(parser)
    parser.add_argument("--state-decimation", type=int, default=None,
                        help="the sim publishes joint state every N physics steps (default: 5, 100 Hz, under "
                             "lockstep; 1, 500 Hz, in realtime)")
    parser.add_argument("--speed", default="max", help="realtime clock: sim pacing 1, 4, max")
    parser.add_argument("--duration", type=float, default=240.0, help="match length, sim seconds")
    parser.add_argument("--pace", default="perception", choices=("none", "perception"),
                        help="realtime clock: the sim waits for perception's detections of each frame (default "
                             "%(default)s)")
    parser.add_argument("--perturb", action="store_true", help="hidden calibration perturbations")
    parser.add_argument("--realism", default="off", choices=("off", "typical", "harsh"),
                        help="sim-to-real effects in the sim (camera, robot readings, world), hidden from the "
                             "services (default %(default)s)")
    parser.add_argument("--record", default=None, metavar="FILE.mcap",
                        help="record the session (a folder, or a path ending in /: a new file per recorder start)")
    parser.add_argument("--video", default=None, metavar="FILE.mp4",
                        help="MP4 of the fixed overview camera, drawn from the bus by this process off the sim's critical "
                             "path (bridge.sim.scene)")
    parser.add_argument("--video-fps", type=float, default=5.0, help="overview frames per sim second (at most 10, the truth's rate)")
    parser.add_argument("--logs", default=None, help="folder for the service logs (default: a temp folder)")
    parser.add_argument("--wall-timeout", type=float, default=0.0, help="give up after this many wall s (0 = auto)")
    parser.add_argument("--no-fast-finish", dest="fast_finish", action="store_false",
                        help="keep perception running after every strategy is DONE (by default it is stopped "
                             "then, so the sim plays the rest of the match without rendering unwatched cameras)")
    parser.add_argument("--json", action="store_true", help="(the JSON line is always printed last)")




def _compute_cost(text: str) -> str:
    try:
        return str(ComputeCost.parse(text))
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_camera_demand_argument(parser: argparse.ArgumentParser) -> None:
    """``--camera-demand auto|on|off`` (``pickbus match``, ``pickbus course run``)."""
    parser.add_argument("--camera-demand", default="auto", choices=("auto", "on", "off"),
                        help="on: the sim renders an arm camera only for the frames perception's clients look at; "
                             "off: whenever anyone subscribes (a full camera stream in a recording); auto "
                             "(default): on under lockstep")


def add_compute_cost_argument(parser: argparse.ArgumentParser) -> None:
    """``--compute-cost MODEL`` (pickbus.bus.compute_cost), for every verb that plays a match."""
    parser.add_argument("--compute-cost", type=_compute_cost, default="zero", metavar="MODEL",
                        help="lockstep: sim time charged per motion or hand command, i.e. per decision: zero "
                             "(default), fixed:S (S sim s; deterministic) or measured[:K] (K x the thread's CPU s "
                             "since its last decision; not deterministic)")


@dataclass
class Plan:
    """What the stack runs: service names in start order, each one's environment and extra arguments."""

    names: list[str]
    env: dict[str, dict[str, str]]
    extra: dict[str, list[str]]


def environment(args: argparse.Namespace, teams: list[str], policy: dict[str, str], cell: str) -> Plan:
    """The services of one match and what they are told (cell, teams, seed, pacing, policies, outputs).

    The start barrier (PICKBUS_WAIT_FOR) and the lease (PICKBUS_LEASE) are compose's, on sim-match;
    the pacing is compose's too unless ``--pace`` says otherwise."""
    players = ["kinematics", "gripper", "referee"] + [f"{r}-{t}" for t in teams for r in ("perception", "strategy")]
    names = ["router", "sim-match", *players]
    common = {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": ",".join(teams), "PICKBUS_DURATION": str(args.duration),
              "PICKBUS_SEED": str(args.seed), "PICKBUS_STRATEGY": args.strategy,
              "PICKBUS_CLOCK": getattr(args, "clock", "realtime"),
              "PICKBUS_COMPUTE_COST": getattr(args, "compute_cost", "zero")}
    env: dict[str, dict[str, str]] = {n: dict(common) for n in names + ["recorder"]}
    env["sim-match"].update({"PICKBUS_SPEED": args.speed, "PICKBUS_PACE": args.pace,
                             "PICKBUS_LOCKSTEP_GRACE": str(getattr(args, "lockstep_grace", 5.0)),
                             "PICKBUS_SIM_DURATION": str(args.duration + 3.0),
                             "PICKBUS_CAMERA_DEMAND": getattr(args, "camera_demand", "auto"),
                             "PICKBUS_STATE_DECIMATION": str(state_decimation(args)),
                             "PICKBUS_REALISM": getattr(args, "realism", "off")})
    for t in teams:
        env[f"strategy-{t}"]["PICKBUS_POLICY"] = policy[t]
    sim_args = ["--perturb"] if args.perturb else []
    extra: dict[str, list[str]] = {"sim-match": sim_args}   # the video is drawn here, not by the sim
    if args.record:  # in place of compose's folder (PICKBUS_RECORD_OUTPUT: /runs/, i.e. ./runs/)
        rec = Path(args.record).resolve()
        if args.record.endswith("/") or rec.is_dir():  # a folder: a new file per recorder start (restarts)
            rec.mkdir(parents=True, exist_ok=True)
            env["recorder"]["PICKBUS_RECORD_OUTPUT"] = str(rec) + "/"
        else:
            rec.parent.mkdir(parents=True, exist_ok=True)
            env["recorder"]["PICKBUS_RECORD_OUTPUT"] = str(rec)
    return Plan(names, env, extra)


class _FastFinish(WatchHooks):
    """Once every strategy reports phase DONE, stop the perception services (the sim then renders
    no camera nobody watches and plays the rest of the match faster)."""

    def __init__(self, node: Node, stack: Stack, teams: list[str], enabled: bool) -> None:
        self.stack, self.teams, self.enabled = stack, teams, enabled
        self.phases: dict[str, str] = {}
        for t in teams:
            node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, self._on_status, service=f"strategy-{t}")

    def _on_status(self, m: common_pb2.ServiceStatus) -> None:
        self.phases[m.service] = m.phase

    def on_score(self, s: match_pb2.MatchScore, seen: Watched) -> None:
        if (self.enabled and seen.finished_at is None
                and all(self.phases.get(f"strategy-{t}") == "DONE" for t in self.teams)):
            seen.finished_at = s.match_time_s
            progress(f"t={s.match_time_s:5.1f}s  every strategy is DONE: perception stopped, "
                      f"the sim plays the rest of the match without cameras")
            for t in self.teams:
                seen.early_codes[f"perception-{t}"] = self.stack.stop_one(f"perception-{t}") or 0


def result(args: argparse.Namespace, policy: dict[str, str], seen: Watched, final: match_pb2.MatchScore,
            codes: dict[str, int], restarts: dict[str, int], wall: float, logs: Path) -> dict[str, Any]:
    """The JSON result of the module doc, for ``args.team`` with every team's details."""
    evs = seen.events
    per_team = {ts.team: {"score": round(ts.score, 1), "static_stacked": ts.static_stacked,
                          "dynamic_stacked": ts.dynamic_stacked, "policy": policy.get(ts.team, ""),
                          "toppled": sum(1 for e in evs if e.team == ts.team and e.kind == "toppled"),
                          "excluded": [{"block": x.block_id, "reason": x.reason, "altitude_mm": round(x.altitude_mm, 1)}
                                       for x in ts.excluded]}
                for ts in final.teams}
    me = per_team.get(args.team, {"score": 0.0, "static_stacked": 0, "dynamic_stacked": 0, "toppled": 0,
                                  "excluded": []})
    result = {"score": me["score"], "static_stacked": me["static_stacked"], "dynamic_stacked": me["dynamic_stacked"],
              "toppled": me["toppled"], "excluded": me["excluded"], "sim_time_s": round(final.match_time_s, 3), "wall_time_s": round(wall, 1),
              "seed": args.seed, "strategy": args.strategy, "team": args.team, "perturbed": args.perturb,
              "realism": getattr(args, "realism", "off"), "compute_cost": getattr(args, "compute_cost", "zero"),
              "teams": per_team, "services": seen.live, "strategies_done_at_s": seen.finished_at,
              "exit_codes": codes, "restarts": restarts, "logs": str(logs),
              "events": [{"team": e.team, "kind": e.kind, "block": e.block_id, "t": round(e.header.stamp_ns * 1e-9, 2)}
                         for e in evs]}
    if args.record:
        result["record"] = str(Path(args.record).resolve())
    if args.video:
        result["video"] = str(Path(args.video).resolve())
    return result


def sim_summary(log: Path) -> dict[str, Any]:
    """From the sim's last log line: ``clock``, ``command_hash`` (:mod:`bridge.sim.digest`),
    ``commands``, and under lockstep ``lockstep`` (releases, steps, dropped participants)."""
    out: dict[str, Any] = {}
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return out
    for line in lines:
        if '"sim stopped"' not in line and '"lockstep summary"' not in line:
            continue
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if rec.get("msg") == "sim stopped":
            out.update({k: rec[k] for k in ("clock", "command_hash", "commands") if k in rec})
        else:
            out["lockstep"] = {k: rec[k] for k in ("releases", "steps", "dropped") if k in rec}
    return out


def run(args: argparse.Namespace) -> int:
    teams = [t.strip() for t in (args.teams or args.team).split(",") if t.strip()]
    if args.team not in teams:
        raise SystemExit(f"--team {args.team} is not in --teams {','.join(teams)}")
    policy = {t: (args.strategy if t == args.team else args.opponent_strategy) for t in teams}
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = match_cell(args.seed)
    logs = Path(args.logs) if args.logs else Path(tempfile.mkdtemp(prefix="pickbus-match-"))
    plan = environment(args, teams, policy, cell)
    graph = load_graph()
    t_wall = time.monotonic()
    video = match_video(args.video, args.video_fps, args.seed, teams, args.perturb)
    def on_event(text: str) -> None:
        if " exited " in text or " restarted " in text:
            progress(text)

    # players restart by their compose policy, the referee on a failure; the sim never (a new sim
    # would be a new match)
    with interrupt_on_term(), Stack(endpoint, logs, graph, supervise=True,
                                    restart={"sim-match": "no", "referee": "on-failure"},
                                    on_event=on_event) as stack, ControlServer(stack, cell, endpoint):
        # the recorder first (after the router), so it sees the session from sim time 0
        first = ["router"] + (["recorder"] if args.record else [])
        stack.start(first, plan.env, plan.extra)
        stack.start(plan.names, plan.env, plan.extra)
        with Node("match", BusConfig(cell=cell, connect=(endpoint,))) as node:
            latch = Latch(node)  # a strategy's successor reads its predecessor's state from here
            seen, _ = watch_match(stack, node, limit_s=args.wall_timeout or (300.0 + args.duration * 30.0),
                                  t_wall=t_wall, logs=logs, video=video,
                                  hooks=_FastFinish(node, stack, teams, args.fast_finish))
            latch.close()
        codes = {**stack.stop(), **seen.early_codes}
        restarts = stack.restarts()
    if video is not None:
        video.close()
    wall = time.monotonic() - t_wall
    if seen.final is None:
        print(json.dumps({"error": "no final score", "logs": str(logs), "seed": args.seed, "team": args.team,
                          "strategy": args.strategy, "wall_time_s": round(wall, 1), "restarts": restarts}))
        return 1
    out = result(args, policy, seen, seen.final, codes, restarts, wall, logs)
    out.update(sim_summary(logs / "sim-match.log"))
    print(json.dumps(out))
    if not args.logs and all(c == 0 for c in codes.values()):
        shutil.rmtree(logs, ignore_errors=True)
    return 0
