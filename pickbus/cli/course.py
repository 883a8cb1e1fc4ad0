"""``pickbus course run PATH/TO/final.py --team blue``: a course solution, unchanged, in a match.

The graph is the match's (``compose.yaml``'s ``match`` profile, :mod:`pickbus.cli.match`): router,
sim-match (start barrier, lease, pacing), kinematics, gripper, referee, perception-<team>, with
the course script in place of ``strategy-<team>``: ``python -m pickbus.course.host SCRIPT`` with the
drop-in ``core`` / ``rospy`` (:mod:`pickbus.course.compat`) and the solution's repository root on
``PYTHONPATH``, run from the script's folder, parameters (``team``, ``--param K=V``) in
``PICKBUS_COURSE_PARAMS``. The script's node is ``strategy-<team>``: its liveliness token (the
arm's lease, and the sim's start barrier) appears when the script's ENTER prompt is answered, so
sim time starts at 0 then.

Time (``--clock``, default lockstep): the script's ``time.time`` / ``monotonic`` / ``perf_counter``
/ ``sleep`` (and ``rospy``'s time) run on the bus clock (:mod:`pickbus.course.clock`), and the
script's node (``strategy-<team>``) is a lockstep participant with every thread it starts: sim time
advances only when the script (and gripper, perception) is done with the present, so a solution
that paces itself with the clock sees the course's world at any machine speed, and the match is a
function of its seed. ``--clock realtime`` paces the sim by ``--speed`` (default 1) instead, the
script's clock still the bus's. ``--wall-time-calls`` gives the script the real ``time`` functions;
a script on the wall clock needs a world on the wall clock, so it implies ``--clock realtime``
(refused with ``--clock lockstep``). The result reports the real-time factor the machine achieved;
with ``--wall-time-calls`` below :data:`RTF_OK` the result says so (``warning``), since the script
then saw a slower world than the course's.

The last stdout line is one JSON object: the match's fields (score, static_stacked,
dynamic_stacked, toppled, excluded, sim_time_s, wall_time_s, events, ...) plus ``script``,
``root``, ``script_exit`` (exit code, error, whether ENTER came), ``real_time_factor``,
``real_time_factor_min`` (the slowest 10 s window) and ``real_time``. Exit code 0 with a final
score, 1 without (e.g. the script failed before ENTER: ``error`` and ``script_exit`` say why).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Sequence

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.cli.match import (Plan, add_camera_demand_argument, add_compute_cost_argument, environment,
                               result as match_result, sim_summary)
from pickbus.bus.lockstep import CLOCK_MODES
from pickbus.cli.watch import WatchHooks, match_video, progress, watch_match
from pickbus.course.host import COMPAT_DIR, TIME_ENV, find_root
from pickbus.launch import Stack, interrupt_on_term, load_graph
from pickbus.launch.graph import ServiceDef

HELP = "Run a course solution (labs/final/final.py) unchanged against the sim: drop-in core and rospy, JSON result."

#: below this real-time factor the result says the machine did not keep up
RTF_OK = 0.9
#: the slowest window of the real-time factor is taken over this many wall seconds
RTF_WINDOW_S = 10.0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    run = sub.add_parser("run", help="play one match with the script as the team's strategy")
    run.add_argument("script", help="the solution's script, e.g. ~/meam520_labs/labs/final/final.py")
    run.add_argument("--team", default="blue", choices=keys.ARMS, help="the script's team (rospy param 'team')")
    run.add_argument("--seed", type=int, default=0, help="world seed")
    run.add_argument("--duration", type=float, default=240.0, help="match length, sim seconds from ENTER")
    run.add_argument("--clock", default=None, choices=CLOCK_MODES,
                     help="lockstep (default): sim time advances only when the script (every thread of it), the "
                          "gripper and perception are done with the present; realtime: --speed (the default with "
                          "--wall-time-calls)")
    run.add_argument("--lockstep-grace", type=float, default=5.0,
                     help="lockstep: wall s a silent participant (e.g. a script thread blocked outside the bus "
                          "clock) holds the clock before it is dropped from the barrier")
    add_compute_cost_argument(run)
    add_camera_demand_argument(run)
    run.add_argument("--wall-time-calls", action="store_true",
                     help="give the script the real time.time/monotonic/perf_counter/sleep (default: the bus "
                          "clock's); implies --clock realtime")
    run.add_argument("--speed", default="1", help="realtime clock: sim pacing (default 1 = real time)")
    run.add_argument("--pace", default="none", choices=("none", "perception"),
                     help="realtime clock: also hold sim time for perception's detections of each frame (default: no)")
    run.add_argument("--perturb", action="store_true", help="hidden calibration perturbations")
    run.add_argument("--realism", default="off", choices=("off", "typical", "harsh"), help="sim-to-real effects")
    run.add_argument("--param", action="append", default=[], metavar="KEY=VALUE",
                     help="another rospy parameter (VALUE parsed as JSON when it can be), repeatable")
    run.add_argument("--root", default=None, help="the solution's repository root (default: found from the script)")
    run.add_argument("--start-timeout", type=float, default=180.0,
                     help="wall s the sim waits for the script's ENTER before giving up")
    run.add_argument("--record", default=None, metavar="FILE.mcap", help="record the session")
    run.add_argument("--video", default=None, metavar="FILE.mp4", help="MP4 from the fixed overview camera")
    run.add_argument("--video-fps", type=float, default=5.0, help="overview frames per sim second")
    run.add_argument("--logs", default=None, help="folder for the service logs, the script's output among them "
                                                   "(strategy-<team>.log; default: a temp folder)")
    run.add_argument("--wall-timeout", type=float, default=0.0, help="give up after this many wall s (0 = auto)")
    run.add_argument("--json", action="store_true", help="(the JSON line is always printed last)")
    run.add_argument("script_args", nargs="*", help="arguments for the script (after --)")


def _params(team: str, pairs: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {"team": team}
    for p in pairs:
        key, eq, value = p.partition("=")
        if not eq or not key:
            raise SystemExit(f"--param {p!r}: use KEY=VALUE")
        try:
            out[key.lstrip("/~")] = json.loads(value)
        except json.JSONDecodeError:
            out[key.lstrip("/~")] = value
    return out


@dataclasses.dataclass
class _Timing:
    """Samples of (wall monotonic s, bus s) once sim time runs: the achieved real-time factor."""

    samples: list[tuple[float, float]] = dataclasses.field(default_factory=list)

    def add(self, wall: float, sim: float) -> None:
        if sim > 0 and (not self.samples or sim > self.samples[-1][1]):
            self.samples.append((wall, sim))

    def overall(self) -> float | None:
        if len(self.samples) < 2 or self.samples[-1][0] <= self.samples[0][0]:
            return None
        (w0, s0), (w1, s1) = self.samples[0], self.samples[-1]
        return (s1 - s0) / (w1 - w0)

    def slowest(self, window_s: float = RTF_WINDOW_S) -> float | None:
        """The lowest factor over any span of at least ``window_s`` wall s (None if none is that long)."""
        best: float | None = None
        for i, (w1, s1) in enumerate(self.samples):
            for w0, s0 in reversed(self.samples[:i]):
                if w1 - w0 >= window_s:
                    r = (s1 - s0) / (w1 - w0)
                    best = r if best is None else min(best, r)
                    break
        return best


class _CourseHooks(WatchHooks):
    """The course run's additions to the watch: the achieved real-time factor, and an end when the
    script exits before the match started (before its ENTER prompt)."""

    def __init__(self, node: Node, stack: Stack, strat: str, timing: _Timing) -> None:
        self.node, self.stack, self.strat, self.timing = node, stack, strat, timing

    def tick(self) -> str | None:
        running = self.node.clock.source == "sim" and self.node.clock.now() > 0
        if running:
            self.timing.add(time.monotonic(), self.node.clock.now())
        if not running and self.stack.finished(self.strat):
            return "the script exited before the match started (before its ENTER prompt)"
        return None

    def suffix(self) -> str:
        r = self.timing.overall()
        return f"  rtf={r:.2f}" if r is not None else ""


def _script_report(path: Path) -> dict[str, Any]:
    try:
        loaded = json.loads(path.read_text())
        return loaded if isinstance(loaded, dict) else {}
    except (OSError, json.JSONDecodeError):
        return {}


def clock_mode(args: argparse.Namespace) -> str:
    """The run's clock: ``--clock``, else lockstep (realtime with ``--wall-time-calls``: a script on
    the wall clock needs a world on it); SystemExit for lockstep with wall-time calls."""
    if args.clock is None:
        return "realtime" if args.wall_time_calls else "lockstep"
    if args.clock == "lockstep" and args.wall_time_calls:
        raise SystemExit("--wall-time-calls needs --clock realtime: under lockstep sim time stands still while "
                         "the script sleeps in wall time")
    return str(args.clock)


def _real_time(timing: _Timing, wall_calls: bool) -> dict[str, Any]:
    rtf, slowest = timing.overall(), timing.slowest()
    out: dict[str, Any] = {"real_time_factor": None if rtf is None else round(rtf, 3),
                           "real_time_factor_min": None if slowest is None else round(slowest, 3),
                           "real_time": rtf is not None and rtf >= RTF_OK}
    if wall_calls and rtf is not None and rtf < RTF_OK:
        out["warning"] = (f"the machine did not keep up with real time: sim time ran at {rtf:.2f}x wall time "
                          f"(slowest {RTF_WINDOW_S:.0f} s: {slowest if slowest is not None else rtf:.2f}x); the "
                          "script's wall-clock sleeps and time.time() saw a slower world than the course's")
    return out


def course_sim(plan: Plan, start_timeout: float) -> None:
    """The sim of a match with a course script in it (``plan`` in place): its start barrier waits
    ``start_timeout`` wall s for the script's ENTER, the arm cameras render what the script reads
    (camera demand, on under lockstep: :mod:`pickbus.course.camera_demand`), and the middle camera
    is there for ``get_mid_rgb`` / ``get_mid_depth`` (rendered only once the script reads it)."""
    plan.extra["sim-match"] = plan.extra.get("sim-match", []) + ["--wait-timeout", str(start_timeout), "--mid-camera"]


def course_side(plan: Plan, graph: dict[str, ServiceDef], team: str, script: Path, root: Path, *,
                params: dict[str, Any], report: Path, time_calls: str = "bus",
                script_args: Sequence[str] = ()) -> None:
    """Put the course script ``script`` (repository root ``root``) in place of ``strategy-<team>``:
    its command in ``graph`` (``python -m pickbus.course.host SCRIPT -- ARGS``) and its environment in
    ``plan`` (the drop-in modules and the root on ``PYTHONPATH``, ``params`` as the rospy parameters,
    ``report`` for the script's exit, ``time_calls`` bus | wall), both in place. The one way a match
    gets a course side (``pickbus course run``, ``pickbus tournament``)."""
    strat = f"strategy-{team}"
    py_path = [str(COMPAT_DIR), str(root)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else [])
    plan.env[strat].update({"PYTHONPATH": os.pathsep.join(py_path), "PYTHONUNBUFFERED": "1",
                            "PICKBUS_COURSE_PARAMS": json.dumps(params),
                            "PICKBUS_COURSE_ROOT": str(root), "PICKBUS_COURSE_REPORT": str(report),
                            TIME_ENV: time_calls})
    graph[strat] = dataclasses.replace(
        graph[strat], command=(sys.executable, "-m", "pickbus.course.host", str(script), "--", *script_args))


def _run(args: argparse.Namespace) -> int:
    script = Path(args.script).expanduser().resolve()
    if not script.is_file():
        raise SystemExit(f"no such script: {script}")
    root = Path(args.root).expanduser().resolve() if args.root else find_root(script)
    team = args.team
    strat = f"strategy-{team}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = f"course{args.seed}"
    logs = Path(args.logs).resolve() if args.logs else Path(tempfile.mkdtemp(prefix="pickbus-course-"))
    logs.mkdir(parents=True, exist_ok=True)
    report = logs / "course-report.json"
    report.unlink(missing_ok=True)
    mode = clock_mode(args)
    time_calls = "wall" if args.wall_time_calls else "bus"
    ns = argparse.Namespace(**{**vars(args), "clock": mode}, strategy="course", fast_finish=False)
    plan = environment(ns, [team], {team: "course"}, cell)   # PICKBUS_CLOCK for every service
    graph = load_graph()
    course_sim(plan, args.start_timeout)
    course_side(plan, graph, team, script, root, params=_params(team, args.param), report=report,
                time_calls=time_calls, script_args=args.script_args)
    pacing = "lockstep" if mode == "lockstep" else f"realtime, speed {args.speed}"
    progress(f"course run: {script} (root {root}) as {strat}, seed {args.seed}, {args.duration:.0f} s, clock "
              f"{pacing}, the script's time calls on the {time_calls} clock; logs in {logs} (the script's output: "
              f"{strat}.log)")
    t_wall = time.monotonic()
    video = match_video(args.video, args.video_fps, args.seed, [team], args.perturb)
    timing = _Timing()

    def on_event(text: str) -> None:
        if " exited " in text or " restarted " in text:
            progress(text)

    # the script is never restarted (a second run would start over mid-match), nor the sim
    with interrupt_on_term(), Stack(endpoint, logs, graph, supervise=True, restart={"sim-match": "no", strat: "no"},
                                    on_event=on_event) as stack:
        stack.start(["router"] + (["recorder"] if args.record else []), plan.env, plan.extra)
        stack.start(plan.names, plan.env, plan.extra)
        with Node("course-runner", BusConfig(cell=cell, connect=(endpoint,))) as node:
            seen, why = watch_match(stack, node, t_wall=t_wall, logs=logs, video=video,
                                    limit_s=args.wall_timeout or (300.0 + args.start_timeout + args.duration * 30.0),
                                    hooks=_CourseHooks(node, stack, strat, timing))
            timing.add(time.monotonic(), node.clock.now())
        codes = {**stack.stop(), **seen.early_codes}
        restarts = stack.restarts()
    if video is not None:
        video.close()
    wall = time.monotonic() - t_wall
    script_exit = _script_report(report)
    extra: dict[str, Any] = {"script": str(script), "root": str(root), "clock": mode, "time_calls": time_calls,
                             "speed": args.speed, "script_exit": script_exit,
                             **_real_time(timing, args.wall_time_calls)}
    if seen.final is None:
        print(json.dumps({"error": why or "no final score", **extra, "logs": str(logs), "seed": args.seed,
                          "team": team, "wall_time_s": round(wall, 1), "restarts": restarts, "exit_codes": codes}))
        return 1
    result = match_result(ns, {team: "course"}, seen, seen.final, codes, restarts, wall, logs)
    result.update(extra)
    result.update(sim_summary(logs / "sim-match.log"))   # clock, command_hash; under lockstep its releases
    if "warning" in result:
        progress(f"warning: {result['warning']}")
    print(json.dumps(result))
    if not args.logs and all(c == 0 for c in codes.values()) and script_exit.get("exit_code", 1) == 0:
        shutil.rmtree(logs, ignore_errors=True)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.action == "run":
        return _run(args)
    raise SystemExit(f"unknown action {args.action!r}; valid: run")
