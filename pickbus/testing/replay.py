"""A recorded sim match replayed onto the gateway: hardware in the loop through playback (the rig
of ``pickbus bench gateway`` and of the replay tests).

:func:`read_recording` takes from an MCAP of a sim match (``pickbus match --record``) what one arm
was told and what the sim made of it: the arm's commands on ``joint_target``, ``joint_trajectory``,
``stop`` and ``gripper_command`` (ids, kinds), the sim's ``command_result`` for each, the motion
phases the sim reported per command, the joint state at each arrival and before the first command.
:func:`replay` moves the gateway's arm to that first configuration, runs ``pickbus play FILE
--topics <the four command keys>`` onto the gateway's cell (the recorded timing, the recorded
command ids) while it watches the gateway's answers, motion states and joint states, and
:func:`compare` says how many commands the gateway accepted of those replayed, which the sim
accepted and the gateway refused (with the gateway's reason), how many motions the sim completed
that the gateway completed too, the tracking error (measured minus commanded joint positions, the
peer's own report) and how far the gateway's arrivals are from the sim's (different arms: the
FR3 of franky-sim against the sim's Panda).

**Realignment: only what the robot cannot reproduce.** The recorded match touched blocks that are
not in franky-sim's world: a guarded move ended because the finger met a block (the sim's bridge
braked it on its ``ContactGuard``: the recorded motion state says ``STOPPED`` with a contact
``stop_cause``; a recording from before guards ran in the bridge has the client's ``stop`` after
it), and where the sim's arm then stood was decided by the block (the contact held it back, and the
stop came when the sim's arm had gone as far as the block let it). The next recorded motion starts from there
(a trajectory's first segment runs from the measured state), so replayed as recorded the gateway
refuses it for the world's sake, not its own (ACCELERATION_LIMIT / VELOCITY_LIMIT / START_TOO_FAR from
an arm that went on through the missing block). The replay therefore plays the recording in segments
(``pickbus play --start/--end``), split before each motion that follows a recorded ``stop`` or a
motion the sim's guard stopped; at each
split, once the arm has braked, it measures how far the gateway's arm is from the sim's recorded
joint state at that command's time, says what the gateway would have answered from where it is
(the same checks), and, when they differ by more than :data:`REALIGN_TOL_RAD`, moves the arm there
with a ``joint_target`` of its own (not a recorded command: never counted as one). Everything is in
the report (``replay_realigned``: before which command, after what, the distance, the joint and the
refusal it avoided). ``realign=False`` replays the recording in one piece as recorded.

**The lease.** The recorded commands carry the recorded client's lease, which this bridge run never
granted; ``pickbus play`` takes the arm's lease as ``player`` for each segment, plays every command
with it and releases it at the segment's end (so the realignment moves between segments find the
arm free), and says on its ``--json`` line how many commands it relayed the lease in
(``replay_relayed_lease``, summed over the segments). ``lease=False`` (``--no-lease``) plays the
recorded leases, and a live bridge refuses them: ``NOT_LEASE_HOLDER ... not from this bridge run``.
What became of every accepted motion (arrived, ended by its recorded stop, or why not):
:mod:`pickbus.testing.replay_outcomes`.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from bridge import limits
from bridge.interface import RobotSpec
from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.testing.replay_outcomes import COMPLETED, outcomes
from pickbus.testing.arm_client import ArmClient
from pickbus.testing.match_runner import MatchRunner
from pickbus.testing.procs import proc_env
from pickbus.v1 import robot_pb2

__all__ = ["Recording", "read_recording", "split_points", "would", "Watch", "play", "replay", "compare", "COMMAND_KEYS",
           "REALIGN_TOL_RAD"]

R = robot_pb2
MS = R.MotionState
#: the arm's command keys a replay sends (key-table row names)
COMMAND_KEYS = ("joint_target", "joint_trajectory", "stop", "gripper_command")
_TYPES: dict[str, Any] = {"pickbus.v1.JointTarget": R.JointTarget, "pickbus.v1.JointTrajectory": R.JointTrajectory,
                          "pickbus.v1.StopCommand": R.StopCommand, "pickbus.v1.GripperCommand": R.GripperCommand,
                          "pickbus.v1.CommandResult": R.CommandResult, "pickbus.v1.MotionState": R.MotionState,
                          "pickbus.v1.JointState": R.JointState}


#: a command: (its type's full name, its id); ids are unique per client, and the gripper service and
#: the strategy's arm client are two clients (their ids may coincide)
CmdKey = tuple[str, int]


@dataclasses.dataclass
class Recording:
    """What the sim was told and did, for one arm. Times: the recording's log time (bus = sim), ns."""

    commands: list[tuple[int, str, CmdKey]]         # (log time, key name, command), in order
    messages: dict[CmdKey, Any]                     # command -> the recorded command
    sim_results: dict[CmdKey, R.CommandResult]      # command -> the sim's answer
    sim_phases: dict[int, set[int]]                 # command id -> motion phases the sim reported
    sim_arrival_q: dict[int, np.ndarray]            # command id -> joint state when the sim reported ARRIVED
    q_start: np.ndarray                             # joint state just before the first command (rad)
    duration_s: float
    t_first: int = 0                                # the recording's first message (log time, ns)
    q_at: dict[CmdKey, np.ndarray] = dataclasses.field(default_factory=dict)   # command -> sim's q then
    sim_guard_stopped: set[int] = dataclasses.field(default_factory=set)   # command ids the sim's guard braked


#: a gateway arm farther than this from the sim's (max over joints, rad) is realigned before a motion
#: that follows a recorded stop
REALIGN_TOL_RAD = 1e-3


def read_recording(path: Path, arm: str = "blue") -> Recording:
    """The arm's commands and the sim's answers from an MCAP recording of a sim match."""
    commands: list[tuple[int, str, CmdKey]] = []
    messages: dict[CmdKey, Any] = {}
    results: dict[CmdKey, R.CommandResult] = {}
    phases: dict[int, set[int]] = {}
    arrival: dict[int, np.ndarray] = {}
    guarded: set[int] = set()
    q_at: dict[CmdKey, np.ndarray] = {}
    q_last: np.ndarray | None = None
    q_start: np.ndarray | None = None
    t_first = t_last = None
    suffix = {f"/robot/{arm}/{k}": k for k in (*COMMAND_KEYS, "command_result", "motion_state", "joint_state")}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, ch, m in reader.iter_messages(log_time_order=True):
            t_first = m.log_time if t_first is None else t_first
            t_last = m.log_time
            kind = next((k for s, k in suffix.items() if ch.topic.endswith(s)), None)
            cls = _TYPES.get(schema.name) if schema is not None else None
            if kind is None or cls is None:
                continue
            msg = cls.FromString(m.data)
            if kind == "joint_state":
                q_last = np.asarray(msg.position, float)
            elif kind == "command_result":
                results.setdefault((msg.command_type, msg.command_id), msg)
            elif kind == "motion_state":
                phases.setdefault(msg.command_id, set()).add(msg.phase)
                if msg.stop_cause != MS.STOP_CAUSE_UNSPECIFIED:
                    guarded.add(msg.command_id)
                if msg.phase == MS.ARRIVED and msg.command_id not in arrival and q_last is not None:
                    arrival[msg.command_id] = q_last
            else:
                if q_start is None and q_last is not None:
                    q_start = q_last
                key = (msg.DESCRIPTOR.full_name, msg.command_id)
                commands.append((m.log_time, kind, key))
                messages[key] = msg
                if q_last is not None:
                    q_at.setdefault(key, q_last)
    if q_start is None:
        raise ValueError(f"{path}: no commands of robot/{arm} after a joint state")
    return Recording(commands, messages, results, phases, arrival, q_start,
                     ((t_last or 0) - (t_first or 0)) * 1e-9, t_first or 0, q_at, guarded)


def split_points(rec: Recording) -> list[tuple[int, str, CmdKey]]:
    """The recorded motions that follow a recorded ``stop`` or a motion the sim's guard stopped
    (gripper commands in between do not count): where the world, not the commands, decided the
    arm's state (see the module docstring)."""
    out = []
    prev: CmdKey | None = None
    for t, k, c in rec.commands:
        if k in ("joint_target", "joint_trajectory") and prev is not None and _world_ended(rec, prev):
            out.append((t, k, c))
        if k != "gripper_command":
            prev = c
    return out


def _world_ended(rec: Recording, c: CmdKey) -> bool:
    """Whether recorded arm command ``c`` is a stop or a motion the sim's guard braked on contact."""
    return isinstance(rec.messages.get(c), R.StopCommand) or c[1] in rec.sim_guard_stopped and \
        c[0] != R.StopCommand.DESCRIPTOR.full_name


def _previous_arm_command(rec: Recording, t_ns: int) -> CmdKey | None:
    before = [c for t, k, c in rec.commands if k != "gripper_command" and t < t_ns]
    return before[-1] if before else None


class Watch:
    """The gateway's answers, motion states and tracking error while the replay runs (callbacks)."""

    def __init__(self, node: Node, arm: str) -> None:
        self.lock = threading.Lock()
        self.results: dict[CmdKey, R.CommandResult] = {}
        self.phases: dict[int, set[int]] = {}
        self.guard_stopped: set[int] = set()   # command ids this bridge's guard braked
        self.arrival_q: dict[int, np.ndarray] = {}
        self.err: list[float] = []
        self.q = np.zeros(7)
        self.realigned: list[dict[str, Any]] = []
        self.segments = 0
        self.played: list[dict[str, Any]] = []   # each segment's ``pickbus play --json`` line
        self._subs = [
            node.subscribe(keys.COMMAND_RESULT, R.CommandResult, self._on_result, arm=arm),
            node.subscribe(keys.MOTION_STATE, R.MotionState, self._on_motion, arm=arm),
            node.subscribe(keys.JOINT_STATE, R.JointState, self._on_joint, arm=arm),
        ]

    def _on_result(self, r: R.CommandResult) -> None:
        with self.lock:
            self.results.setdefault((r.command_type, r.command_id), r)

    def _on_motion(self, m: R.MotionState) -> None:
        with self.lock:
            self.phases.setdefault(m.command_id, set()).add(m.phase)
            if m.stop_cause != MS.STOP_CAUSE_UNSPECIFIED:
                self.guard_stopped.add(m.command_id)
            if m.phase == MS.ARRIVED and m.command_id not in self.arrival_q:
                self.arrival_q[m.command_id] = self.q.copy()

    def _on_joint(self, js: R.JointState) -> None:
        q = np.asarray(js.position, float)
        with self.lock:
            self.q = q
            if len(js.position_cmd) == 7:
                self.err.append(float(np.max(np.abs(q - np.asarray(js.position_cmd)))))


def play(rec_path: Path, rec: Recording, bus: BusConfig, arm: str, rate: float, lo_ns: int | None,
          hi_ns: int | None, env: dict[str, str] | None = None, lease: bool = True,
          follow_clock: bool = False, after_arrivals: bool = False) -> dict[str, Any]:
    """``pickbus play`` of the arm's command keys from log time ``lo_ns`` to ``hi_ns`` (None: the ends);
    its ``--json`` summary. ``env``: the player's environment (default: ``bus``'s router and cell);
    ``follow_clock``: timed on the target's bus clock (a sim's, ``--follow-clock``); ``after_arrivals``:
    each motion after the previous one's live end (``--after-arrivals``)."""
    topics = [f"pickbus/*/robot/{arm}/{k}" for k in COMMAND_KEYS]
    cmd = ["play", str(rec_path), "--topics", *topics, "--cell", bus.cell,
           "--rate", str(rate), "--no-progress", "--json", "--latched", *([] if lease else ["--no-lease"]),
           *(["--follow-clock"] if follow_clock else []), *(["--after-arrivals"] if after_arrivals else [])]
    if lo_ns is not None:
        cmd += ["--start", f"{(lo_ns - rec.t_first) * 1e-9:.9f}"]
    if hi_ns is not None:
        cmd += ["--end", f"{(hi_ns - rec.t_first) * 1e-9:.9f}"]
    out = MatchRunner(env or proc_env(bus), timeout_s=rec.duration_s / max(rate, 1e-3) + 120).run(cmd)
    if out.returncode != 0:
        raise RuntimeError(f"pickbus play failed ({'timed out' if out.timed_out else out.returncode}):\n"
                           f"{out.stderr[-3000:]}")
    return out.result or {}


def would(spec: RobotSpec, msg: Any, q: np.ndarray) -> str:
    """What the gateway's checks say to recorded motion ``msg`` from ``q``: '' (accepted) or CODE: why."""
    if isinstance(msg, R.JointTrajectory):
        v, _ = limits.check_trajectory(spec, msg, q)
    elif isinstance(msg, R.JointTarget):
        v, _ = limits.check_target(spec, msg)
    else:
        return ""
    return "" if v.ok else f"{R.RefusalCode.Name(v.code)}: {v.message}"


def _realign(rec: Recording, watch: Watch, cl: ArmClient, spec: RobotSpec, split: tuple[int, str, CmdKey]) -> None:
    """Before recorded motion ``split`` (after a recorded stop or a guard's stop): wait for the arm
    to brake (or, where nothing stopped it, to arrive), then move it to the sim's joint state at that
    command's time if it is farther than REALIGN_TOL_RAD; noted."""
    _, key, c = split
    q_sim = rec.q_at.get(c)
    if q_sim is None:
        return
    prev = _previous_arm_command(rec, split[0])
    prev_id = prev[1] if prev is not None else 0
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:   # the braking done (STOPPED) or the move done (ARRIVED), the arm at rest
        with watch.lock:
            braked = bool(watch.phases.get(prev_id, set()) & {MS.STOPPED, MS.ARRIVED})
        if braked:
            break
        time.sleep(0.05)
    time.sleep(0.2)
    with watch.lock:
        q_gw = watch.q.copy()
    d = np.abs(q_gw - q_sim)
    after = "stop" if prev is not None and isinstance(rec.messages.get(prev), R.StopCommand) else "guard stop"
    note: dict[str, Any] = {"before_command_id": c[1], "key": key, "after": after,
                            "distance_mrad": round(1e3 * float(d.max()), 2), "joint": int(np.argmax(d)) + 1,
                            "would_refuse": would(spec, rec.messages.get(c), q_gw), "moved": False}
    if d.max() > REALIGN_TOL_RAD:
        try:
            cl.move(q_sim, timeout_s=60.0)
            note["moved"] = True
        except (AssertionError, TimeoutError) as e:   # refused (e.g. outside the FR3's limits) or no arrival
            note["realign_failed"] = str(e)
    watch.realigned.append(note)


def replay(rec_path: Path, rec: Recording, bus: BusConfig, node: Node, cl: ArmClient, arm: str = "blue",
           rate: float = 1.0, spec: RobotSpec | None = None, realign: bool = True, *,
           env: dict[str, str] | None = None, lease: bool = True, follow_clock: bool = False,
           after_arrivals: bool = False) -> Watch:
    """Move the arm to the recording's first configuration, then ``pickbus play`` its commands onto
    ``bus``: in segments, realigned after recorded stops (``spec``: the gateway's limits, for what it
    would have answered; see the module docstring), or in one piece (``realign=False``). ``env``:
    the player's environment (a ``secure`` bus's secrets); ``lease=False``: ``--no-lease``;
    ``follow_clock``: ``--follow-clock`` (a sim target: timed on its clock, not the wall);
    ``after_arrivals``: ``--after-arrivals`` (a wall-clock target: each motion after the last one's end)."""
    cl.move(rec.q_start, timeout_s=120.0)
    watch = Watch(node, arm)
    splits = split_points(rec) if realign and spec is not None else []
    bounds: list[int | None] = [None, *[t - 500 for t, _, _ in splits], None]   # 0.5 us before each split
    for i, (lo, hi) in enumerate(zip(bounds, bounds[1:])):
        if i > 0 and spec is not None:
            _realign(rec, watch, cl, spec, splits[i - 1])
        watch.played.append(play(rec_path, rec, bus, arm, rate, lo, hi, env, lease, follow_clock, after_arrivals))
        watch.segments += 1
    deadline = time.monotonic() + 30.0   # the last motion's end
    while time.monotonic() < deadline:
        with watch.lock:
            last = rec.commands[-1][2] if rec.commands else ("", 0)
            done = last in watch.results and (watch.phases.get(last[1], set()) & {MS.ARRIVED, MS.STOPPED}
                                               or rec.commands[-1][1] == "gripper_command")
        if done:
            break
        time.sleep(0.2)
    time.sleep(1.0)
    return watch


def _own_limits(spec: RobotSpec, msg: Any) -> str:
    """Why a recorded trajectory breaks ``spec``'s limits on its own (started where it starts), or ''."""
    if not isinstance(msg, R.JointTrajectory) or not msg.points:
        return ""
    v, _ = limits.check_trajectory(spec, msg, np.asarray(msg.points[0].position, float))
    return "" if v.ok else f"{R.RefusalCode.Name(v.code)}: {v.message}"


def _after(rec: Recording, watch: Watch, c: CmdKey) -> str:
    """What came before refused command ``c``: ``stop`` (a guarded move stopped: the gateway's arm
    braked elsewhere than the sim's), ``refused`` (the previous motion was refused here: a cascade)
    or ``unfinished`` (the previous motion had not arrived here when it came: the peer lags the
    reference, or the FR3's lower limits make it slower)."""
    order = [x for _, k, x in rec.commands if k != "gripper_command"]
    i = order.index(c) if c in order else 0
    if i == 0:
        return "first"
    prev = order[i - 1]
    if _world_ended(rec, prev):
        return "stop"
    r = watch.results.get(prev)
    if r is not None and not r.accepted:
        return "refused"
    return "unfinished"


def compare(rec: Recording, watch: Watch, spec: RobotSpec) -> dict[str, Any]:
    """The replay's figures (see the module docstring). ``spec``: the gateway's limits; a refusal is
    ``own_limits`` when the recorded trajectory breaks them wherever the arm is, else ``start_state``
    (the arm was not where the sim's was when it came; ``after`` says what came before, see :func:`_after`)."""
    done = {MS.ARRIVED, MS.STOPPED}
    with watch.lock:
        ids = [c for _, _, c in rec.commands]
        kinds = {c: k for _, k, c in rec.commands}
        answered = [c for c in ids if c in watch.results]
        accepted = [c for c in answered if watch.results[c].accepted]
        sim_ok = [c for c in ids if c in rec.sim_results and rec.sim_results[c].accepted]
        refused = {c: watch.results[c] for c in sim_ok if c in watch.results and not watch.results[c].accepted}
        motions = [c for c in sim_ok if kinds[c] in ("joint_target", "joint_trajectory")]
        sim_done = [c for c in motions if rec.sim_phases.get(c[1], set()) & done]
        gw_done = [c for c in sim_done if watch.phases.get(c[1], set()) & done]
        both = [c[1] for c in gw_done if c[1] in rec.sim_arrival_q and c[1] in watch.arrival_q]
        diff = [float(np.max(np.abs(watch.arrival_q[c] - rec.sim_arrival_q[c]))) for c in both]
        err = np.asarray(watch.err) if watch.err else np.zeros(1)
        realigned = list(watch.realigned)
        ends = outcomes(rec, watch.results, watch.phases, watch.guard_stopped)
    n_motions = sum(1 for _, k, _ in rec.commands if k in ("joint_target", "joint_trajectory"))
    return {
        "replay_segments": watch.segments,
        "replay_realigned": realigned,
        "replay_realign_moves": sum(1 for r in realigned if r.get("moved")),
        "replay_commands": len(ids),
        "replay_commands_answered": len(answered),
        "replay_commands_accepted": len(accepted),
        "replay_sim_accepted": len(sim_ok),
        "replay_refused_sim_accepted": [
            {"command_id": c[1], "key": kinds[c], "code": R.RefusalCode.Name(r.code), "reason": r.message,
             "cause": "own_limits" if _own_limits(spec, rec.messages.get(c)) else "start_state",
             "after": _after(rec, watch, c)}
            for c, r in refused.items()],
        "replay_refused_after": {a: sum(1 for c in refused if _after(rec, watch, c) == a)
                                 for a in ("first", "stop", "refused", "unfinished")},
        "replay_refused_own_limits": sum(1 for c in refused if _own_limits(spec, rec.messages.get(c))),
        "replay_motions_sim_completed": len(sim_done),
        "replay_motions_completed": len(gw_done),
        "replay_relayed_lease": sum(int(p.get("replay_relayed_lease", 0)) for p in watch.played),
        # --after-arrivals: commands held for the previous motion's end on the target, and waits timed out
        "replay_arrival_waits": sum(int(p.get("arrival_waits", 0)) for p in watch.played),
        "replay_arrival_timeouts": sum(int(p.get("arrival_timeouts", 0)) for p in watch.played),
        "replay_motions": n_motions,
        "replay_motions_accepted": len(ends),
        "replay_motions_accepted_completed": sum(1 for e in ends if e["outcome"] in COMPLETED),
        "replay_motion_outcomes": dict(collections.Counter(e["outcome"] for e in ends)),
        "replay_motions_not_completed": [e for e in ends if e["outcome"] not in COMPLETED],
        "replay_motions_stopped_by_recorded_stop": [e for e in ends if e["outcome"] == "stopped_by_recorded_stop"],
        "replay_motions_stopped_by_guard": [e for e in ends if e["outcome"] == "stopped_by_guard"],
        "replay_guarded_motions_recorded": len(rec.sim_guard_stopped),
        "replay_tracking_err_rms_mrad": round(1e3 * float(np.sqrt(np.mean(err ** 2))), 2),
        "replay_tracking_err_max_mrad": round(1e3 * float(err.max()), 2),
        "replay_arrival_vs_sim_max_mrad": round(1e3 * max(diff), 2) if diff else None,
        "replay_arrival_vs_sim_median_mrad": round(1e3 * float(np.median(diff)), 2) if diff else None,
    }
