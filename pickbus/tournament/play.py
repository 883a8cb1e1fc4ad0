"""One tournament match: red against blue on one bus, one sim, one turntable, in lockstep.

Input: a :class:`~.pairing.MatchSpec`, the two :class:`~.entries.Entry` objects, :class:`Settings`
(duration, limits, timeouts) and a work folder. Output: the match's result dict (written by the
caller as ``matches/<id>.json``): ``red`` / ``blue`` each with ``entry``, ``score``, stacked
counts, ``forfeit`` (None, or why), ``exit`` (code, description, when, before or after ENTER),
``errors``, ``cpu_s`` and ``log_tail``; the referee's ``events``; ``scores_over_time`` ([match s,
red, blue] at each change of the referee's score); ``end`` (why watching ended); ``void`` (pickbus
itself failed: the match does not count).

The match is :mod:`pickbus.cli.match`'s graph (:func:`pickbus.cli.match.environment`) with both
teams; a course side is put in with :func:`pickbus.cli.course.course_side` (the one code path
``pickbus course run`` uses), a built-in side is compose's strategy service with its policy. Each
side's command runs under :mod:`.limits`, never restarted; a course side runs from its own copy of
its repository root (``<work>/<team>-<entry>/``, removed after the match). Watching is
:func:`pickbus.cli.watch.watch_match`, bounded by the match's wall timeout; before sim time starts
the match ends as soon as a side has exited and the other has exited or is ready (a forfeit needs
no play), and the sim gives up on a side that never answers ENTER after ``start_timeout`` wall s.
Once it runs, a side that holds the lockstep clock on one tick for ``hang_timeout`` wall s (the
coordinator's ``lockstep/state``: a busy loop, a thread stuck outside the bus clock) has hung: it
forfeits and the match ends there.

A side forfeits (first reason that applies): it exceeded a limit; it hung; it exited before sim
time started (crashed, or ended without playing); it crashed (exit code not 0) during the match;
it was never ready (no ENTER) within ``start_timeout``; the match hit its wall timeout without a
final score and this side made it slow (:meth:`.holds.ClockHolds.blame`: the lockstep clock waited
for it a third of the match's wall time or more, and far longer than for pickbus's own services; a
timeout nobody on the field caused makes the match void). A side whose script simply ends (exit 0)
during the match does not forfeit; it plays no more.

Under ``Settings.secure`` (the default) the match runs under the secure profile: a secrets folder of
its own (``<work>/secrets``), every service and both sides authenticated, and the router's ACL lets
``strategy-<colour>`` command, lease and query only its own arm. The sim renders its overview camera
at a few frames a match (:mod:`.strip`), kept in the result as ``overview`` for the report.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.cli.course import course_side, course_sim
from pickbus.cli.match import Plan, environment, match_cell, result as match_result
from pickbus.cli.watch import WatchHooks, Watched, watch_match
from pickbus.errors import PickbusError
from pickbus.launch import Stack, describe_exit, load_graph
from pickbus.launch.health import LaunchError
from pickbus.security import make_secrets
from pickbus.security.identities import SERVICES, TOURNAMENT_IDENTITY
from pickbus.tournament.entries import Entry
from pickbus.tournament.holds import ClockHolds
from pickbus.tournament.limits import DEFAULTS, Limits, limit_reason, wrap
from pickbus.tournament.pairing import MatchSpec
from pickbus.tournament.strip import FRAMES, OverviewStrip, overview_rate
from pickbus.v1 import camera_pb2, lockstep_pb2, match_pb2

__all__ = ["Settings", "play_match", "void_result", "TEAMS", "LOG_TAIL_LINES"]

TEAMS = ("red", "blue")
LOG_TAIL_LINES = 40
_CLK_TCK = os.sysconf("SC_CLK_TCK")


@dataclass(frozen=True)
class Settings:
    """How every match of a tournament is played."""

    duration: float = 240.0
    limits: Limits = DEFAULTS
    start_timeout: float = 60.0
    lockstep_grace: float = 5.0
    match_timeout: float = 0.0   # wall s; 0: start_timeout + 120 + 10 x duration
    hang_timeout: float = 60.0   # wall s a side may hold the lockstep clock on one tick
    realism: str = "off"
    #: the secure profile: every service and side authenticates, and the ACL lets a side command only
    #: its own arm (a secrets folder per match, in its work folder)
    secure: bool = True
    overview_frames: int = FRAMES   # intervals of the match in the report's overview strip (0: none)

    def wall_limit(self) -> float:
        return self.match_timeout or (self.start_timeout + 120.0 + 10.0 * self.duration)


def _cpu_s(pid: int) -> float | None:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2:].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK


@dataclass
class _Exit:
    code: int
    at_s: float | None      # match s (None: before sim time started)


class _Referee(WatchHooks):
    """What the tournament watches besides the score: each side's exit and CPU, who holds the lockstep
    clock (:mod:`.holds`), the score over time, the overview strip and whether the match can still start."""

    def __init__(self, node: Node, stack: Stack, hang_timeout: float, strip: OverviewStrip | None) -> None:
        self.node, self.stack = node, stack
        self.holds = ClockHolds(hang_timeout, TEAMS)
        node.subscribe(keys.LOCKSTEP_STATE, lockstep_pb2.LockstepState,
                       lambda m: self.holds.on_state(m, time.monotonic()))
        self.strip = strip
        if strip is not None:
            node.subscribe(keys.OVERVIEW_IMAGE, camera_pb2.CameraImage, strip.on_frame, queue_size=4)
        self.exits: dict[str, _Exit] = {}
        self.cpu: dict[str, float] = {}
        self.ready: set[str] = set()
        self.started = False
        self.samples: list[list[float]] = []

    def tick(self) -> str | None:
        now = self.node.clock.now() if self.node.clock.source == "sim" else 0.0
        self.started = self.started or now > 0
        self.holds.check(time.monotonic())
        if self.holds.hangs:
            return f"{' and '.join(sorted(self.holds.hangs))} hung (held the lockstep clock)"
        for t in TEAMS:
            r = self.stack.find(f"strategy-{t}")
            if r is None or t in self.exits:
                continue
            c = _cpu_s(r.popen.pid)
            if c is not None:
                self.cpu[t] = c
            if self.stack.finished(f"strategy-{t}"):
                self.exits[t] = _Exit(int(r.popen.returncode), now if self.started else None)
        if self.started:
            return None
        live = set(self.node.live_services(0.3))
        self.ready |= {t for t in TEAMS if f"strategy-{t}" in live}
        if self.exits and all(t in self.exits or t in self.ready for t in TEAMS):
            gone = " and ".join(sorted(self.exits))
            return f"the match cannot start: {gone} exited before sim time started"
        return None

    def on_score(self, s: match_pb2.MatchScore, seen: Watched) -> None:
        by = {ts.team: round(ts.score, 1) for ts in s.teams}
        row = [round(s.match_time_s, 2), by.get("red", 0.0), by.get("blue", 0.0)]
        if not self.samples or self.samples[-1][1:] != row[1:]:
            self.samples.append(row)


def _copy_root(entry: Entry, dest: Path) -> tuple[Path, Path]:
    """A copy of the entry's repository root in ``dest``: (its script, its root) there."""
    assert entry.root is not None and entry.script is not None
    if dest.exists():
        shutil.rmtree(dest)
    shutil.copytree(entry.root, dest, symlinks=True,
                    ignore=shutil.ignore_patterns(".git", "__pycache__", "*.pyc", ".venv", "venv"))
    return dest / entry.script.relative_to(entry.root), dest


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def _report(path: Path) -> dict[str, Any]:
    try:
        loaded = json.loads(path.read_text())
        return loaded if isinstance(loaded, dict) else {}
    except (OSError, ValueError):
        return {}


def _namespace(spec: MatchSpec, settings: Settings) -> argparse.Namespace:
    """What :func:`pickbus.cli.match.environment` and ``result`` read, for a tournament match."""
    return argparse.Namespace(seed=spec.seed, duration=settings.duration, strategy="tournament", clock="lockstep",
                              speed="max", pace="none", lockstep_grace=settings.lockstep_grace,
                              camera_demand="auto", state_decimation=None, realism=settings.realism,
                              perturb=False, video=None, video_fps=5.0, record=None, team="blue",
                              fast_finish=False)


def _forfeit(entry: Entry, code: int | None, ex: _Exit | None, report: dict[str, Any], log: str,
             cpu: float | None, settings: Settings, started: bool, ready: bool, final: bool,
             slow: str | None, hang: str | None) -> str | None:
    """Why the side forfeits (None: it does not); ``slow``: why the match's wall timeout is its fault."""
    limit = limit_reason(code, log, settings.limits, cpu) if code is not None else None
    if limit:
        return limit
    if hang:
        return hang
    error = str(report.get("error") or "") or (describe_exit(code) if code is not None else "")
    what = "ENTER" if entry.kind == "course" else "the match started"
    if ex is not None:
        if ex.at_s is None:
            when = "before ENTER" if entry.kind == "course" and not report.get("started") else \
                "before sim time started"
            if code == 0:
                return f"exited {when} (never played)"
            return f"crashed {when}: {error}"
        if code != 0:
            return f"crashed at t={ex.at_s:.1f} s: {error}"
        return None
    if not started and not ready:
        return f"not ready within the start timeout ({settings.start_timeout:.0f} wall s; no {what})"
    if slow and not final:
        return f"the match did not end within {settings.wall_limit():.0f} wall s (--match-timeout): {slow}"
    return None


def _secure(plan: Plan, cell: str, work: Path) -> BusConfig:
    """Put the match under the secure profile: a fresh secrets folder for ``cell`` in ``work`` (every
    identity of the graph and the tournament's own), ``PICKBUS_SECRETS`` for every service and the
    router; the tournament node's bus config."""
    secrets = work / "secrets"
    make_secrets(secrets, cell, (*SERVICES, TOURNAMENT_IDENTITY))
    for name in {*plan.names, "router"}:
        plan.env.setdefault(name, {})["PICKBUS_SECRETS"] = str(secrets)
    return BusConfig(cell=cell, secrets=str(secrets))


def play_match(spec: MatchSpec, entries: dict[str, Entry], settings: Settings, work: Path) -> dict[str, Any]:
    """Play ``spec`` (see the module doc); logs in ``work/logs``."""
    sides = {"red": entries[spec.red], "blue": entries[spec.blue]}
    logs = work / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    ns = _namespace(spec, settings)
    cell = match_cell(spec.seed)
    policy = {t: (e.policy if e.kind == "builtin" else "course") for t, e in sides.items()}
    plan = environment(ns, list(TEAMS), policy, cell)
    graph = load_graph()
    copies: list[Path] = []
    reports: dict[str, Path] = {}
    if any(e.kind == "course" for e in sides.values()):
        course_sim(plan, settings.start_timeout)
    else:
        plan.extra["sim-match"] = plan.extra.get("sim-match", []) + ["--wait-timeout", str(settings.start_timeout)]
    strip = OverviewStrip(settings.duration) if settings.overview_frames > 0 else None
    if strip is not None:
        rate = overview_rate(settings.duration, settings.overview_frames)
        plan.extra["sim-match"] = plan.extra.get("sim-match", []) + ["--overview-rate", f"{rate:.9g}"]
    cfg = BusConfig(cell=cell, secrets="")
    if settings.secure:
        cfg = _secure(plan, cell, work)
    for t, e in sides.items():
        strat = f"strategy-{t}"
        if e.kind == "course":
            script, root = _copy_root(e, work / f"{t}-{e.name}")
            copies.append(root)
            reports[t] = logs / f"course-report-{t}.json"
            reports[t].unlink(missing_ok=True)
            course_side(plan, graph, t, script, root, params={"team": t}, report=reports[t])
        graph[strat] = dataclasses.replace(graph[strat], command=wrap(graph[strat].command, settings.limits))
    t_wall = time.monotonic()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    seen, why, codes = Watched(), "", {}
    hooks: _Referee | None = None
    void = ""
    try:
        with Stack(endpoint, logs, graph, supervise=True,
                   restart={"sim-match": "no", "referee": "on-failure", "strategy-red": "no", "strategy-blue": "no"}
                   ) as stack:
            stack.start(["router"], plan.env, plan.extra)
            stack.start(plan.names, plan.env, plan.extra)
            with Node(TOURNAMENT_IDENTITY, dataclasses.replace(cfg, connect=(endpoint,))) as node:
                hooks = _Referee(node, stack, settings.hang_timeout, strip)
                seen, why = watch_match(stack, node, limit_s=settings.wall_limit(), t_wall=t_wall, logs=logs,
                                        hooks=hooks)
                hooks.tick()
            codes = {**stack.stop(), **seen.early_codes}
    except (LaunchError, PickbusError, OSError) as exc:
        void = f"pickbus could not run the match: {type(exc).__name__}: {exc}"
    finally:
        for c in copies:
            shutil.rmtree(c, ignore_errors=True)
    wall = time.monotonic() - t_wall
    h = hooks
    timed_out = seen.final is None and why.startswith("no final score within")
    slow = h.holds.blame(wall) if h is not None and timed_out else {}
    per_team: dict[str, Any] = {}
    events: list[dict[str, Any]] = []
    if seen.final is not None:
        res = match_result(ns, policy, seen, seen.final, codes, {}, wall, logs)
        per_team, events = res["teams"], res["events"]
    last = h.samples[-1] if h is not None and h.samples else [0.0, 0.0, 0.0]
    out_sides: dict[str, Any] = {}
    for i, (t, e) in enumerate(sides.items()):
        strat = f"strategy-{t}"
        ex = h.exits.get(t) if h is not None else None
        code = ex.code if ex is not None else codes.get(strat)
        log = _read(logs / f"{strat}.log")
        report = _report(reports[t]) if t in reports else {}
        cpu = h.cpu.get(t) if h is not None else None
        forfeit = None if void else _forfeit(
            e, code, ex, report, log[-20000:], cpu, settings, bool(h and h.started), bool(h and t in h.ready),
            seen.final is not None, slow.get(t), h.holds.hangs.get(t) if h is not None else None)
        mine = per_team.get(t, {})
        errors = [x for x in (str(report.get("error") or ""),
                              describe_exit(code) if code not in (None, 0) else "") if x]
        out_sides[t] = {
            "entry": e.name, "kind": e.kind, "describe": e.describe(),
            "score": float(mine.get("score", last[1 + i])), "static_stacked": int(mine.get("static_stacked", 0)),
            "dynamic_stacked": int(mine.get("dynamic_stacked", 0)), "toppled": int(mine.get("toppled", 0)),
            "forfeit": forfeit,
            "exit": {"code": code, "describe": describe_exit(code) if code is not None else None,
                     "before_the_end": ex is not None, "at_s": ex.at_s if ex is not None else None,
                     "entered": bool(report.get("started")) if e.kind == "course" else None},
            "errors": errors, "cpu_s": None if cpu is None else round(cpu, 1),
            "lockstep_dropped": h.holds.dropped.get(t, 0) if h is not None else 0,
            "clock_held_s": round(h.holds.held_s.get(t, 0.0), 1) if h is not None else 0.0,
            "log_tail": [ln[:400] for ln in log.splitlines()[-LOG_TAIL_LINES:]],
        }
    samples = list(h.samples) if h is not None else []
    if seen.final is not None:
        by = {ts.team: round(ts.score, 1) for ts in seen.final.teams}
        samples.append([round(seen.final.match_time_s, 2), by.get("red", 0.0), by.get("blue", 0.0)])
    if not void and seen.final is None and not any(s["forfeit"] for s in out_sides.values()):
        void = f"no final score and no side at fault: {why or 'unknown'}"
    return {"id": spec.id, "seed": spec.seed, "round": spec.round, "duration_s": settings.duration,
            "red": out_sides["red"], "blue": out_sides["blue"], "final": seen.final is not None,
            "sim_time_s": round(seen.final.match_time_s, 2) if seen.final is not None else None,
            "wall_s": round(wall, 1), "end": why or "final score", "void": void or None,
            "events": events, "scores_over_time": samples, "logs": str(logs), "secure": settings.secure,
            "overview": strip.sorted_frames() if strip is not None else [],
            "exit_codes": {k: int(v) for k, v in codes.items()}}


def void_result(spec: MatchSpec, entries: dict[str, Entry], settings: Settings, why: str) -> dict[str, Any]:
    """The result of a match pickbus could not play (``why``): void, no side at fault."""
    def side(e: Entry) -> dict[str, Any]:
        return {"entry": e.name, "kind": e.kind, "describe": e.describe(), "score": 0.0, "static_stacked": 0,
                "dynamic_stacked": 0, "toppled": 0, "forfeit": None, "exit": {}, "errors": [why], "cpu_s": None,
                "lockstep_dropped": 0, "clock_held_s": 0.0, "log_tail": []}

    return {"id": spec.id, "seed": spec.seed, "round": spec.round, "duration_s": settings.duration,
            "red": side(entries[spec.red]), "blue": side(entries[spec.blue]), "final": False, "sim_time_s": None,
            "wall_s": 0.0, "end": why, "void": f"pickbus failed: {why}", "events": [], "scores_over_time": [],
            "overview": [],
            "logs": "", "exit_codes": {}}
