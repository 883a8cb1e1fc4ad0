"""``pickbus play --after-arrivals``: an arm's next motion waits until the one before it has ended
on the live bridge, as the recorded client waited.

A replay of arm commands on the wall clock is open loop. The recorded client sent its next motion
once its last one had ended (it watched the arm's motion state); the replay sends it when its
recorded time comes, and a bridge whose arm runs slower than the recorded one (a robot simulator
short of CPU, a real arm with lower limits, a lower ``--rate`` misjudged) gets it before the arm is
where the motion starts, and refuses it (``START_TOO_FAR``). ``--rate`` can only guess the margin.

With ``--after-arrivals`` the player first reads the recording's motion states (``robot/<arm>/
motion_state``, recorded from the bridge) beside the commands it plays. A motion
(``joint_target``, ``joint_trajectory``) or gripper command recorded after the arm's previous motion
had ended (``ARRIVED`` or ``STOPPED``) is held until that motion has ended on the live bridge (its
motion state; a refusal on ``command_result`` ends it too: nothing moves), then goes out the
recorded delay after that end (scaled by ``--rate``); the messages after it keep their recorded
spacing from there. A command recorded while the previous motion still ran (a preemption, a stop)
keeps its recorded time, and so does every other message. Only motions this run played are
waited for (the first motion of a ``--start`` window, or of each ``--loop`` pass, waits for
nothing), and a wait ends after ``--arrival-timeout`` wall seconds (counted) rather than holding
the replay forever.

Counted on the ``--json`` line: ``arrival_waits`` (motions held for their predecessor's end),
``arrival_held_s`` (wall seconds they waited beyond their recorded time, in all) and
``arrival_timeouts``. Wall-clock pacing only: under ``--lockstep`` or ``--follow-clock`` bus time
already orders the replay.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterable, NamedTuple

from pickbus.bus import keys
from pickbus.bus.endpoints import undeclare_all
from pickbus.bus.node import Node, Subscriber
from pickbus.mcap.reader import Recording
from pickbus.v1 import robot_pb2 as R

__all__ = ["ArrivalGate", "ArrivalPlan", "Hold", "HELD_KEYS", "MOTION_KEYS", "plan_arrivals"]

#: the command keys (under ``robot/<arm>/``) of motions: each ends ARRIVED or STOPPED
MOTION_KEYS: dict[str, type[R.JointTarget] | type[R.JointTrajectory]] = {
    "joint_target": R.JointTarget, "joint_trajectory": R.JointTrajectory}
#: the command keys held for the end of the arm's previous motion (a stop never is: safety first)
HELD_KEYS = (*MOTION_KEYS, "gripper_command")
_ENDED = (R.MotionState.ARRIVED, R.MotionState.STOPPED)


class Hold(NamedTuple):
    """A recorded command that waits for the end of ``after_id`` (the same arm's previous motion),
    then goes out ``delay_ns`` (log ns, before ``--rate``) after it, as recorded."""

    arm: str
    after_id: int
    delay_ns: int


@dataclass
class ArrivalPlan:
    """From the recording, keyed by (channel id, log time ns): the motion commands to play, their
    (arm, command id); and the commands that wait for the previous motion's end (:class:`Hold`)."""

    motions: dict[tuple[int, int], tuple[str, int]]
    holds: dict[tuple[int, int], Hold]

    @property
    def arms(self) -> list[str]:
        return sorted({arm for arm, _ in self.motions.values()})


def _arm_key(topic: str) -> tuple[str, str] | None:
    """(arm, key) of ``pickbus/<cell>/robot/<arm>/<key>``, else None."""
    p = keys.split_key(topic)
    if p is None or p.service != "robot" or not p.arm:
        return None
    return p.arm, p.topic[len(p.arm) + 1:]


def plan_arrivals(recording: Recording, played: Iterable[int], lo: int, hi: int) -> ArrivalPlan:
    """The plan for the played channels ``played`` between log times ``lo`` and ``hi`` (ns): each
    played motion command, and the holds (see the module docstring) read from the same arms'
    recorded motion states."""
    channels = recording.channels
    held_cids: dict[int, tuple[str, str]] = {}   # channel -> (arm, command key)
    for cid in played:
        ak = _arm_key(channels[cid].topic)
        if ak is not None and ak[1] in HELD_KEYS:
            held_cids[cid] = ak
    arms = {arm for arm, _ in held_cids.values()}
    state_cids: dict[int, str] = {}
    for cid, ch in channels.items():
        ak = _arm_key(ch.topic)
        if ak is not None and ak[1] == "motion_state" and ak[0] in arms:
            state_cids[cid] = ak[0]
    motions: dict[tuple[int, int], tuple[str, int]] = {}
    holds: dict[tuple[int, int], Hold] = {}
    last: dict[str, int] = {}             # arm -> its latest motion command id, as played
    ended: dict[tuple[str, int], int] = {}  # (arm, command id) -> log time of its recorded end
    for cid, t, data in recording.messages(lo, hi, [*held_cids, *state_cids]):
        if cid in state_cids:
            ms = R.MotionState.FromString(data)
            if ms.phase in _ENDED:
                ended.setdefault((state_cids[cid], ms.command_id), t)
            continue
        arm, key = held_cids[cid]
        prev = last.get(arm)
        if prev is not None and (arm, prev) in ended:
            holds[(cid, t)] = Hold(arm, prev, t - ended[(arm, prev)])
        if key in MOTION_KEYS:
            cmd_id = int(MOTION_KEYS[key].FromString(data).command_id)
            motions[(cid, t)] = (arm, cmd_id)
            last[arm] = cmd_id
    return ArrivalPlan(motions, holds)


class ArrivalGate:
    """``plan`` played at ``rate`` (0: as fast as the bus takes it): the live ends of the motions
    this run played (motion states and refusals on the target cell's bridges), and the holds."""

    def __init__(self, node: Node, plan: ArrivalPlan, timeout_s: float, rate: float) -> None:
        self.plan = plan
        self.rate = float(rate)
        self.timeout_s = float(timeout_s)
        self._cond = threading.Condition()
        self._ended: dict[tuple[str, int], int] = {}   # (arm, command id) -> perf ns its end was seen
        self._played: set[tuple[str, int]] = set()
        self._interrupted = False
        self.waits = 0
        self.held_ns = 0
        self.timeouts = 0
        self._subs: list[Subscriber[Any]] = []
        for arm in plan.arms:
            self._subs.append(node.subscribe(keys.MOTION_STATE, R.MotionState, self._on_state(arm), arm=arm))
            self._subs.append(node.subscribe(keys.COMMAND_RESULT, R.CommandResult, self._on_result(arm), arm=arm))

    def _end(self, arm: str, command_id: int) -> None:
        with self._cond:
            self._ended.setdefault((arm, command_id), time.perf_counter_ns())
            self._cond.notify_all()

    def _on_state(self, arm: str) -> Callable[[R.MotionState], None]:
        def on(ms: R.MotionState) -> None:
            if ms.phase in _ENDED:
                self._end(arm, int(ms.command_id))
        return on

    def _on_result(self, arm: str) -> Callable[[R.CommandResult], None]:
        def on(r: R.CommandResult) -> None:
            if not r.accepted:   # refused: that motion never runs, so it has ended
                self._end(arm, int(r.command_id))
        return on

    def new_pass(self) -> None:
        """A pass over the window begins (``--loop``): the same recorded ids are played again, so
        the motions played and ended so far are forgotten."""
        with self._cond:
            self._played.clear()
            self._ended.clear()

    def sent(self, cid: int, t: int) -> None:
        """This run published the message of channel ``cid`` at log time ``t`` (of its motions,
        only those are waited for)."""
        motion = self.plan.motions.get((cid, t))
        if motion is not None:
            with self._cond:
                self._played.add(motion)

    def hold(self, cid: int, t: int, due_ns: int | None) -> int:
        """Before the message of channel ``cid`` at log time ``t`` goes out at perf ns ``due_ns``
        (its recorded time; None: no deadline, ``--rate max``): if it waits for a motion this run
        played, block until that motion has ended (see :meth:`_wait`). The ns it must go out later
        than ``due_ns`` to keep the recorded delay after that end (0: not later, not held, or no
        deadline), counted in ``arrival_held_s``."""
        h = self.plan.holds.get((cid, t))
        end = self._wait(h) if h is not None else None
        if h is None or end is None or due_ns is None or self.rate <= 0:
            return 0
        late = max(0, end + int(h.delay_ns / self.rate) - due_ns)
        self.held_ns += late
        return late

    def interrupt(self) -> None:
        """The replay stops: a wait in progress ends now (and every later one at once)."""
        with self._cond:
            self._interrupted = True
            self._cond.notify_all()

    def _wait(self, hold: Hold) -> int | None:
        """Block until ``hold``'s predecessor has ended (or the timeout, or :meth:`interrupt`); the
        perf ns of its end (now, after a timeout), or None when this run did not play it (no wait)."""
        key = (hold.arm, hold.after_id)
        with self._cond:
            if key not in self._played:
                return None
            self.waits += 1
            deadline = time.monotonic() + self.timeout_s
            while key not in self._ended and not self._interrupted:
                left = deadline - time.monotonic()
                if left <= 0:
                    self.timeouts += 1
                    return time.perf_counter_ns()
                self._cond.wait(left)
            return self._ended.get(key, time.perf_counter_ns())

    def stats(self) -> dict[str, object]:
        return {"arrival_waits": self.waits, "arrival_held_s": round(self.held_ns / 1e9, 3),
                "arrival_timeouts": self.timeouts}

    def close(self) -> None:
        undeclare_all(self._subs)
