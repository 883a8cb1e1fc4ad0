"""What became of each recorded motion on a replay (:mod:`pickbus.testing.replay`).

A recorded motion (``joint_target`` / ``joint_trajectory``) accepted on the replay ended one way:

- ``arrived``: the bridge reported ARRIVED for it.
- ``stopped_by_guard``: the replay's bridge braked it on its ``ContactGuard`` (a guarded move that
  met a block here too, as the sim's did: the guard travels with the recorded command).
- ``stopped_by_recorded_stop``: the next recorded arm command is a ``stop`` and the bridge braked
  for it (STOPPING / STOPPED of that stop): a guarded move, which the recording's client ended where
  its finger met a block. That is how the recorded motion ended too (the sim reported no ARRIVED
  for it); on a peer without blocks (franky-sim) the stop comes at the recorded time, the arm has
  gone a little farther down, and the realignment puts it back (see the replay's module docstring).
- ``preempted``: the next recorded motion came before this one arrived (``reason`` says whether the
  sim's did arrive: the peer is slower, or it was preempted in the recording too).
- ``recording_ended``: the last recorded motion, still running when the recorded match ended (the
  sim reported no arrival for it, and its stop, if it was a guarded move, was never recorded): the
  replay has nothing that could end it either.
- ``not_arrived``: none of these by the end of the replay (``reason``: the last phase seen).

:func:`outcomes` lists them; the replay counts a motion completed when it ``arrived`` or was
``stopped_by_recorded_stop``, and explains every other one by its reason.
"""

from __future__ import annotations

from typing import Any, Protocol

from pickbus.v1 import robot_pb2 as R

__all__ = ["outcomes", "COMPLETED"]

MS = R.MotionState
#: the outcomes that count as a completed motion
COMPLETED = ("arrived", "stopped_by_guard", "stopped_by_recorded_stop")
CmdKey = tuple[str, int]


class _Rec(Protocol):
    commands: list[tuple[int, str, CmdKey]]
    sim_phases: dict[int, set[int]]
    sim_guard_stopped: set[int]


def outcomes(rec: _Rec, results: dict[CmdKey, R.CommandResult], phases: dict[int, set[int]],
             guard_stopped: set[int] | None = None) -> list[dict[str, Any]]:
    """One entry per recorded motion the replay's bridge accepted: command id, key, outcome, reason.
    ``guard_stopped``: the command ids the replay's bridge braked on their guard."""
    guard_stopped = guard_stopped or set()
    arm_cmds = [(k, c) for _, k, c in rec.commands if k != "gripper_command"]
    out: list[dict[str, Any]] = []
    for i, (k, c) in enumerate(arm_cmds):
        r = results.get(c)
        if k not in ("joint_target", "joint_trajectory") or r is None or not r.accepted:
            continue
        seen = phases.get(c[1], set())
        nxt = arm_cmds[i + 1] if i + 1 < len(arm_cmds) else None
        sim_arrived = MS.ARRIVED in rec.sim_phases.get(c[1], set())
        if MS.ARRIVED in seen:
            outcome, why = "arrived", ("a guarded move that met no block here (the sim's guard stopped it on contact)"
                                       if c[1] in rec.sim_guard_stopped else "")
        elif c[1] in guard_stopped and seen & {MS.STOPPING, MS.STOPPED}:
            outcome = "stopped_by_guard"
            why = ("a guarded move braked on contact by this bridge, as the sim's was" if c[1] in rec.sim_guard_stopped
                   else "a guarded move braked on contact by this bridge (the sim's was not)")
        elif nxt is not None and nxt[0] == "stop" and phases.get(nxt[1][1], set()) & {MS.STOPPING, MS.STOPPED}:
            outcome = "stopped_by_recorded_stop"
            why = (f"ended by recorded stop {nxt[1][1]}, as in the recording (a guarded move: the sim's finger met a "
                   "block)" if not sim_arrived else f"ended by recorded stop {nxt[1][1]} (the sim's arrived first)")
        elif nxt is not None and nxt[0] in ("joint_target", "joint_trajectory") and nxt[1] in results:
            outcome = "preempted"
            why = (f"recorded motion {nxt[1][1]} came before it arrived; " +
                   ("the sim's had arrived by then (this arm is slower)" if sim_arrived
                    else "preempted in the recording too"))
        elif nxt is None and not sim_arrived and c[1] not in rec.sim_guard_stopped:
            outcome = "recording_ended"
            why = ("the recorded match ended while it ran (the sim reported no arrival and the recording has no "
                   "stop after it): nothing in the recording ends it")
        else:
            last = max(seen) if seen else 0
            outcome = "not_arrived"
            why = f"last phase {MS.Phase.Name(last) if last else 'none seen'} at the end of the replay"  # type: ignore[arg-type]
        out.append({"command_id": c[1], "key": k, "outcome": outcome, "reason": why})
    return out
