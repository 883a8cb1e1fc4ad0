"""Oversized and flooding input for the bridge of a :class:`~pickbus.testing.fuzz.FuzzCell`.

:func:`huge_trajectory` sends one ``joint_trajectory`` of a million points (about 69 MB) or of a
given payload size (100 MB), :func:`flood` sends 10,000 joint targets within a second. Each
returns a :class:`StressResult`: what the bridge answered (refusal codes with their text), whether
it stayed up, the bridge process's peak RSS (VmHWM) before and after, and the counters its status
reports for it. Commands carry the arm's lease (taken over first) so that they reach the bridge's
own checks. :class:`~pickbus.testing.fuzz.SafetyMonitor` watches the arm meanwhile.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import zenoh

from pickbus.bus import keys
from pickbus.bus.codec import encoding_for
from pickbus.errors import BusError
from pickbus.testing.fuzz import FUZZ_ATTACHMENT, FuzzCell, SafetyMonitor, Results, Statuses, trajectory_bytes
from pickbus.v1 import robot_pb2

__all__ = ["StressResult", "huge_trajectory", "flood", "take_lease"]

_POINT_BYTES = 69  # one serialized trajectory point of trajectory_bytes()


class StressResult(NamedTuple):
    """One oversized / flooding input and what became of it.

    sent: commands sent; payload_mb: the largest payload (MB); answers: refusal code (or
    ``accepted``) -> count; messages: a few refusal texts; unanswered: commands without a result;
    delivered: the bridge received it at all (its ``received`` counter moved); alive: the bridge
    process is still running; rss_before_mb / rss_after_mb: its VmHWM; counters: the deltas of its
    arm status counters, between a status published after the results were first listened to and
    one after the last answer; other_answers: the first answer's code (or ``accepted``) -> count of
    the commands besides these that the bridge answered meanwhile (another client's, such as a
    strategy whose lease was taken over); violations: values outside the limits seen meanwhile;
    wall_s: how long the input took to send and be answered.

    Every command the bridge received in the counters' window was answered after the results were
    listened to, so ``counters["received"] - sent <= sum(other_answers.values())`` and
    ``counters["dropped"] - counters["dropped_stops"] <= answers["PREEMPTED"] + other_answers["PREEMPTED"]``,
    exactly, whatever else runs (a stop dropped from the inbox, such as another client's brake, is
    answered accepted: its brake went straight to the control loop).
    """

    name: str
    sent: int
    payload_mb: float
    answers: dict[str, int]
    messages: list[str]
    unanswered: int
    delivered: bool
    alive: bool
    rss_before_mb: float
    rss_after_mb: float
    counters: dict[str, int]
    other_answers: dict[str, int]
    violations: list[str]
    wall_s: float

    def summary(self) -> dict[str, Any]:
        return dict(self._asdict())


def take_lease(cell: FuzzCell, holder: str = "fuzzer") -> str:
    """Take the arm's lease over for ``holder`` (the fuzz node's name); its id ("" if none)."""
    if cell.node is None:
        raise BusError("the fuzz cell is closed")
    req = robot_pb2.LeaseRequest(action=robot_pb2.LeaseRequest.TAKEOVER, holder=holder)
    rep = cell.node.query(keys.LEASE, req, robot_pb2.LeaseReply, arm=cell.arm, timeout_s=10.0)
    return rep.lease_id if rep.granted else ""


def _current_q(cell: FuzzCell) -> list[float]:
    if cell.node is None:
        raise BusError("the fuzz cell is closed")
    sub = cell.node.subscribe(keys.JOINT_STATE, robot_pb2.JointState, queue_size=1, arm=cell.arm)
    try:
        return list(sub.wait_latest(10.0).position_cmd)
    finally:
        sub.undeclare()


def _run(cell: FuzzCell, name: str, payloads: list[tuple[int, bytes]], wait_s: float, pace_s: float = 0.0) -> StressResult:
    node = cell.node
    if node is None:
        raise BusError("the fuzz cell is closed")
    arm_status = f"robot/{cell.arm}"
    statuses = Statuses(node)
    results = Results(node, cell.arm)
    safety = SafetyMonitor(node, cell.arm, cell.model)
    try:
        # a status made after the results were listened to: whatever it has not counted yet is answered to us
        before = statuses.counters_after([arm_status], time.monotonic(), 10.0).get(arm_status, {})
        rss0 = cell.peak_rss_mb("sim")
        t0 = time.monotonic()
        enc = encoding_for(robot_pb2.JointTrajectory if name.endswith("trajectory") else robot_pb2.JointTarget)
        key = (keys.JOINT_TRAJECTORY if name.endswith("trajectory") else keys.JOINT_TARGET).expr(cell.cell, cell.arm)
        pub = node.session.declare_publisher(key, encoding=enc, congestion_control=zenoh.CongestionControl.BLOCK)
        for i, (_, data) in enumerate(payloads):
            pub.put(data, attachment=FUZZ_ATTACHMENT)
            if pace_s:
                ahead = t0 + (i + 1) * pace_s - time.monotonic()
                if ahead > 0:
                    time.sleep(ahead)
        t_sent = time.monotonic()
        end = t_sent + wait_s
        last = payloads[-1][0]
        while time.monotonic() < end and not results.get(last) and cell.alive().get("sim", False):
            time.sleep(0.2)
        time.sleep(1.5)  # the answers to the rest; the next status
        after = statuses.counters_after([arm_status], time.monotonic() + 0.01, 5.0).get(arm_status, {})
        answers: dict[str, int] = {}
        messages: list[str] = []
        unanswered = 0
        ours = {cid for cid, _ in payloads}
        for cid in ours:
            got = results.get(cid)
            if not got:
                unanswered += 1
            for r in got[:1]:
                code = _code(r)
                answers[code] = answers.get(code, 0) + 1
                if not r.accepted and len(messages) < 3 and r.message not in messages:
                    messages.append(r.message)
        others: dict[str, int] = {}
        for cid in results.ids():
            if cid not in ours:
                code = _code(results.get(cid)[0])
                others[code] = others.get(code, 0) + 1
        delta = {k: v - before.get(k, 0) for k, v in after.items() if v != before.get(k, 0)}
        return StressResult(name, len(payloads), round(max(len(d) for _, d in payloads) / 1e6, 1), answers, messages,
                            unanswered, delta.get("received", 0) > 0 or bool(answers),
                            bool(cell.alive().get("sim", False)), round(rss0, 1), round(cell.peak_rss_mb("sim"), 1),
                            delta, others, list(safety.violations), round(time.monotonic() - t0, 2))
    finally:
        safety.close()
        results.close()
        statuses.close()


def _code(r: robot_pb2.CommandResult) -> str:
    return "accepted" if r.accepted else robot_pb2.RefusalCode.Name(r.code)


def huge_trajectory(cell: FuzzCell, *, points: int = 1_000_000, payload_mb: float | None = None,
                    lease: str = "", command_id: int = 77_000_001, wait_s: float = 120.0) -> StressResult:
    """One ``joint_trajectory`` of ``points`` points at the current configuration (or as many as
    make ``payload_mb`` MB), 1 ms apart, sent under ``lease``."""
    if payload_mb is not None:
        points = int(payload_mb * 1e6 / _POINT_BYTES)
    q = _current_q(cell)
    data = trajectory_bytes(points, q, command_id=command_id)
    if lease:  # the lease field (15, a string) appended: fields may come in any order
        data += b"\x7a" + _varint(len(lease)) + lease.encode()
    name = f"{points}_point_trajectory" if payload_mb is None else f"{payload_mb:g}_mb_trajectory"
    return _run(cell, name, [(command_id, data)], wait_s)


def flood(cell: FuzzCell, *, n: int = 10_000, within_s: float = 1.0, lease: str = "",
          first_id: int = 88_000_001, wait_s: float = 60.0) -> StressResult:
    """``n`` joint targets around the current configuration (+-0.05 rad on joint 1) within ``within_s``."""
    q = _current_q(cell)
    payloads = []
    for i in range(n):
        target = list(q)
        target[0] += 0.05 * (1 if i % 2 else -1) * (i / n)
        msg = robot_pb2.JointTarget(command_id=first_id + i, position=target, velocity_scale=0.5, lease=lease)
        payloads.append((first_id + i, msg.SerializeToString()))
    return _run(cell, f"flood_{n}_targets", payloads, wait_s, pace_s=within_s / n)


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        if n:
            out.append(b | 0x80)
        else:
            out.append(b)
            return bytes(out)
