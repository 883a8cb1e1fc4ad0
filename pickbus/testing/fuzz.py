"""Property-based fuzzing of every bus input of a running cell (tests and ``pickbus bench fuzz``).

:class:`FuzzCell` starts real services as processes on a private router (the compose graph through
:class:`pickbus.launch.Stack`: router, sim, kinematics, gripper, perception, strategy, referee,
recorder, the Foxglove view). :func:`run_fuzz` then sends hypothesis-generated bad input
(:mod:`pickbus.testing.fuzz_payloads`: random bytes, truncated and wrong-type messages, bad
encodings, NaN / inf / huge / out-of-limit values, out-of-order and duplicate sequence numbers) to
every key a service subscribes to and every queryable, all derived from the key table
(:data:`pickbus.bus.keys.KEYS`: ``sub`` and ``query`` rows, and the ``pub`` rows the services
consume), and checks:

- every service stays up: its process alive and its liveliness token never gone;
- no caught exception either (``handler_error``, ``internal_error``, ``intake_error`` counters):
  both count as crashes in :attr:`FuzzReport.crashes`;
- every query is answered, a bad one with an error (``reply_err`` with the reject code, or the
  reply's own code / ``ok = false``);
- every reject is counted in the consumer's ``ServiceStatus`` counters (``decode_error``,
  ``wrong_type``, ``bad_encoding``; the fuzzer decodes each payload itself to know which);
- nothing outside the Panda's limits reaches the robot: the bridge's ``joint_state`` (measured
  positions, the tracked reference ``position_cmd`` and its rate) and ``gripper_state`` stay inside
  the world's limits the whole time.

Every fuzz sample carries the Zenoh attachment :data:`FUZZ_ATTACHMENT`, so the monitors here skip
the fuzzer's own fake joint states and statuses. A well-formed ``clock`` is the sim's authority over
time (the bus has no authentication), so the clock gets only malformed input.
"""

from __future__ import annotations

import itertools
import math
import os
import struct
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import zenoh
from google.protobuf.message import Message
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hyp_seed
from hypothesis import strategies as st

from pickbus.bus import keys, wire
from pickbus.bus.codec import DecodeFailure, decode
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.errors import BusError, ConfigError
from pickbus.kin.panda import PandaModel
from pickbus.launch import Stack, load_graph
from pickbus.testing.fuzz_payloads import Case, case_strategy, pickbus_types
from pickbus.v1 import common_pb2, robot_pb2
from pickbus.world.config import load_world

__all__ = ["FuzzCell", "FuzzReport", "Target", "targets", "run_fuzz", "FUZZ_ATTACHMENT", "DEFAULT_SERVICES",
           "CONSUMERS", "SafetyMonitor", "peak_rss_mb", "trajectory_bytes", "CRASH_COUNTERS", "fuzz_counts"]

FUZZ_ATTACHMENT = b"pickbus-fuzz"
#: The arms a fuzz cell simulates (each with its perception and strategy).
DEFAULT_ARMS = ("blue", "red")
DEFAULT_SERVICES = ("router", "sim", "kinematics", "gripper", "perception-blue", "strategy-blue", "perception-red",
                    "strategy-red", "referee", "recorder", "view")
#: Counters of exceptions a service caught (a bug, though not a dead process): each one is a crash.
CRASH_COUNTERS = ("handler_error", "internal_error", "intake_error", "callback_error", "derive_error")
#: The reject counters every node keeps (:mod:`pickbus.bus.codec`).
REJECT_CODES = ("decode_error", "wrong_type", "bad_encoding")
#: Kinds a row may get (default: all); a well-formed clock would be a second sim, not bad input.
_MALFORMED = ("random", "truncated", "wrong_type", "bad_encoding")
ROW_KINDS: dict[str, tuple[str, ...]] = {"clock": _MALFORMED}
_CLOCKED = ("kinematics", "gripper", "perception-{arm}", "strategy-{arm}", "referee")
#: Who subscribes to (or answers) each row, with ``{arm}`` for the fuzzed arm: the services whose
#: ServiceStatus must count a reject on it. The recorder records every key raw (it rejects nothing).
CONSUMERS: dict[str, tuple[str, ...]] = {
    "clock": _CLOCKED,
    "joint_state": ("perception-{arm}", "strategy-{arm}"),
    "gripper_state": ("gripper", "strategy-{arm}"),
    "camera_image": ("perception-{arm}",),
    "motion_state": ("strategy-{arm}",),
    "command_result": ("gripper", "strategy-{arm}"),
    "joint_target": ("sim",), "joint_trajectory": ("sim",), "joint_stream": ("sim",), "stop": ("sim",),
    "gripper_command": ("sim",),
    "detections": ("strategy-{arm}",), "turntable": ("strategy-{arm}",), "gripper_events": ("strategy-{arm}",),
    "sim_truth": ("referee",), "match_start": ("strategy-{arm}",),
    "fk": ("kinematics",), "jacobian": ("kinematics",), "ik": ("kinematics",), "plan": ("kinematics",),
    "gripper_action": ("gripper",), "predict": ("perception-{arm}",), "lease": ("sim",),
}
_GHOST = "fuzz-ghost"  # the service name put in ``{service}`` templates (nobody's real status)


def peak_rss_mb(pid: int) -> float:
    """The peak resident set size of process ``pid`` (VmHWM from /proc), MB; 0.0 if unreadable."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return 0.0


class Target(NamedTuple):
    """One fuzzed input: a key-table row (for one arm), its concrete key, the input type and who consumes it."""

    row: str
    key: str
    kind: str                       # "sub" | "pub" | "query"
    cls: type[Message]
    reply_cls: type[Message] | None
    consumers: tuple[str, ...]
    arm: str | None = None          # the arm of an ``{arm}`` row

    @property
    def name(self) -> str:
        """The row, with its arm for an arm's row (``joint_target/red``): how the report names it."""
        return self.row if self.arm is None else f"{self.row}/{self.arm}"


def targets(cell: str, arms: str | Sequence[str] = ("blue",), running: Sequence[str] = DEFAULT_SERVICES) -> list[Target]:
    """Every row of the key table that carries a message (not liveliness tokens), once per arm of
    ``arms`` for a row with ``{arm}``.

    ``consumers`` keeps only the services in ``running`` (a row without an arm: the consumers of
    every arm). Rows whose type is unknown are skipped.
    """
    wire.load_types()
    arm_list = [arms] if isinstance(arms, str) else list(arms)
    out = []
    for row in keys.KEYS:
        if row.kind == "token":
            continue
        cls = wire.message_class(row.msg_type)
        if cls is None:
            continue
        reply = wire.message_class(row.reply_type) if row.reply_type else None
        svc = _GHOST if "{service}" in row.template else None
        topic = "fuzz" if "{topic}" in row.template else None   # a topic nobody uses
        for a in (arm_list if "{arm}" in row.template else [None]):
            who: list[str] = []
            for c in CONSUMERS.get(row.name, ()):
                for x in ([a] if a is not None else arm_list):
                    name = c.format(arm=x)
                    if name in running and name not in who:
                        who.append(name)
            out.append(Target(row.name, row.expr(cell, a, svc, topic), row.kind, cls, reply, tuple(who), a))
    return out


def trajectory_bytes(points: int, q: Sequence[float], dt_s: float = 0.001, command_id: int = 1) -> bytes:
    """A serialized JointTrajectory of ``points`` points at ``q`` (rad), ``dt_s`` apart, built
    without a million Python messages (a few seconds for 10^6 points)."""
    pos = b"\x0a\x38" + struct.pack("<7d", *q)  # field 1, packed doubles, 56 bytes
    parts = [robot_pb2.JointTrajectory(command_id=command_id).SerializeToString()]
    for i in range(points):
        body = pos + b"\x19" + struct.pack("<d", (i + 1) * dt_s)  # field 3 (time_from_start_s), fixed64
        parts.append(b"\x1a" + bytes([len(body)]) + body)      # field 3 of JointTrajectory: points
    return b"".join(parts)


def _counters(msg: common_pb2.ServiceStatus) -> dict[str, int]:
    return {c.name: int(c.value) for c in msg.counters}


def _fuzzed(sample: zenoh.Sample) -> bool:
    att = sample.attachment
    return att is not None and att.to_bytes() == FUZZ_ATTACHMENT


class SafetyMonitor:
    """Watches the bridge's real ``joint_state`` and ``gripper_state`` of one arm (skipping fuzzed
    samples) and records every value outside the limits.

    Measured positions may overshoot a limit by ``measured_tol_rad`` (contact in the physics); the
    reference the controller tracks (``position_cmd``) must stay inside (1e-6 rad) and move no faster
    than the velocity limits (5 % slack).
    """

    def __init__(self, node: Node, arm: str, model: PandaModel, gripper_max_width: float = 0.08,
                 measured_tol_rad: float = 0.02) -> None:
        self.model = model
        self.max_width = gripper_max_width
        self.tol = measured_tol_rad
        self.samples = 0
        self.violations: list[str] = []
        self._last: tuple[int, list[float]] | None = None
        self._lock = threading.Lock()
        self._subs = [
            node.session.declare_subscriber(keys.JOINT_STATE.expr(node.cell, arm), self._on_joint),
            node.session.declare_subscriber(keys.GRIPPER_STATE.expr(node.cell, arm), self._on_gripper),
        ]

    def _bad(self, text: str) -> None:
        with self._lock:
            if len(self.violations) < 50:
                self.violations.append(text)

    def _on_joint(self, sample: zenoh.Sample) -> None:
        if _fuzzed(sample):
            return
        try:
            m = decode(sample.payload.to_bytes(), str(sample.encoding), robot_pb2.JointState)
        except DecodeFailure as exc:
            self._bad(f"the bridge published an undecodable joint_state: {exc}")
            return
        self.samples += 1
        lo, hi, vmax = self.model.q_lower, self.model.q_upper, self.model.v_max
        q, cmd, t = list(m.position), list(m.position_cmd), m.header.stamp_ns
        if len(q) != 7 or len(cmd) != 7 or not all(math.isfinite(x) for x in q + cmd):
            self._bad(f"joint_state t={t}: not 7 finite positions/references: {q} {cmd}")
            return
        for i in range(7):
            if not lo[i] - self.tol <= q[i] <= hi[i] + self.tol:
                self._bad(f"joint_state t={t}: joint {i + 1} measured {q[i]:.4f} outside [{lo[i]}, {hi[i]}]")
            if not lo[i] - 1e-6 <= cmd[i] <= hi[i] + 1e-6:
                self._bad(f"joint_state t={t}: joint {i + 1} reference {cmd[i]:.6f} outside [{lo[i]}, {hi[i]}]")
        last = self._last
        if last is not None and t > last[0]:
            dt = (t - last[0]) * 1e-9
            for i in range(7):
                v = abs(cmd[i] - last[1][i]) / dt
                if v > vmax[i] * 1.05 + 1e-9:
                    self._bad(f"joint_state t={t}: joint {i + 1} reference moves at {v:.3f} rad/s > {vmax[i]}")
        self._last = (t, cmd)

    def _on_gripper(self, sample: zenoh.Sample) -> None:
        if _fuzzed(sample):
            return
        try:
            m = decode(sample.payload.to_bytes(), str(sample.encoding), robot_pb2.GripperState)
        except DecodeFailure as exc:
            self._bad(f"the bridge published an undecodable gripper_state: {exc}")
            return
        if not (math.isfinite(m.width) and -1e-3 <= m.width <= self.max_width + 1e-3):
            self._bad(f"gripper_state t={m.header.stamp_ns}: width {m.width} outside [0, {self.max_width}]")

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


class _Statuses:
    """The latest ServiceStatus of every service (``pickbus/<cell>/*/status`` and the arms'
    ``robot/<arm>/status``), with its wall receive time; fuzzed samples are skipped."""

    def __init__(self, node: Node) -> None:
        self.latest: dict[str, tuple[float, common_pb2.ServiceStatus]] = {}
        self._lock = threading.Lock()
        self._subs = [node.session.declare_subscriber(f"pickbus/{node.cell}/*/status", self._on),
                      node.session.declare_subscriber(f"pickbus/{node.cell}/robot/*/status", self._on)]

    def _on(self, sample: zenoh.Sample) -> None:
        if _fuzzed(sample):
            return
        try:
            m = decode(sample.payload.to_bytes(), str(sample.encoding), common_pb2.ServiceStatus)
        except DecodeFailure:
            return
        with self._lock:
            self.latest[m.service] = (time.monotonic(), m)

    def counters_after(self, names: Sequence[str], t_min: float, timeout_s: float) -> dict[str, dict[str, int]]:
        """Each service's counters from a status received after ``t_min`` (monotonic s); waits."""
        end = time.monotonic() + timeout_s
        while True:
            with self._lock:
                got = {n: _counters(self.latest[n][1]) for n in names
                       if n in self.latest and self.latest[n][0] >= t_min}
            if len(got) == len(names) or time.monotonic() > end:
                return got
            time.sleep(0.1)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()


class _Results:
    """The bridge's command results (real ones only), by command id."""

    def __init__(self, node: Node, arm: str) -> None:
        self.by_id: dict[int, list[robot_pb2.CommandResult]] = {}
        self._lock = threading.Lock()
        self._sub = node.session.declare_subscriber(keys.COMMAND_RESULT.expr(node.cell, arm), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        if _fuzzed(sample):
            return
        try:
            m = decode(sample.payload.to_bytes(), str(sample.encoding), robot_pb2.CommandResult)
        except DecodeFailure:
            return
        with self._lock:
            self.by_id.setdefault(m.command_id, []).append(m)

    def get(self, cid: int) -> list[robot_pb2.CommandResult]:
        with self._lock:
            return list(self.by_id.get(cid, ()))

    def close(self) -> None:
        self._sub.undeclare()


class FuzzCell:
    """Real services of the compose graph on a private router (a context manager: leaving stops them).

    The sim runs at real time with both arms of ``arms`` and the camera at ``camera_rate_hz`` (sim
    time; perception still gets real images), each strategy plays ``static`` with a match too long
    to end, the referee does not exit on a final score and the recorder writes into ``log_dir``.
    ``services`` defaults to the router, sim, kinematics, gripper, referee, recorder and view, and
    each arm's perception and strategy. :attr:`arm` is the first arm (the stress inputs' arm).
    """

    def __init__(self, services: Sequence[str] | None = None, *, cell: str | None = None,
                 arms: Sequence[str] = DEFAULT_ARMS, seed: int = 0, log_dir: Path | None = None,
                 camera_rate_hz: float = 2.0, start_timeout_s: float = 180.0) -> None:
        if not arms or any(x not in keys.ARMS for x in arms):
            raise ConfigError(f"fuzz cell arms must be some of {', '.join(keys.ARMS)}; got {list(arms)}")
        self.arms = tuple(arms)
        self.arm = self.arms[0]
        self.services = tuple(services) if services is not None else tuple(
            s for s in DEFAULT_SERVICES if not s.endswith(tuple(f"-{x}" for x in keys.ARMS if x not in self.arms)))
        self.cell = cell or f"fuzz{os.getpid()}"
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.bus = BusConfig(cell=self.cell, connect=(self.endpoint,))
        self.log_dir = log_dir or Path(tempfile.mkdtemp(prefix="pickbus-fuzz-"))
        self.model = PandaModel.from_world(load_world())
        self.stack = Stack(self.endpoint, self.log_dir, load_graph())
        teams = ",".join(self.arms)
        env: dict[str, dict[str, str]] = {n: {"PICKBUS_CELL": self.cell, "PICKBUS_TEAMS": teams} for n in self.services}
        env.setdefault("sim", {}).update({"PICKBUS_SEED": str(seed), "PICKBUS_SPEED": "1"})
        for n in ("strategy-blue", "strategy-red", "referee"):
            env.setdefault(n, {}).update({"PICKBUS_DURATION": "1000000", "PICKBUS_POLICY": "static",
                                          "PICKBUS_EXIT_ON_FINAL": "0"})
        env.setdefault("recorder", {})["PICKBUS_RECORD_OUTPUT"] = str(self.log_dir / "fuzz.mcap")
        extra = {"sim": ["--camera-rate", str(camera_rate_hz)], "view": ["--port", str(free_port())]}
        self.node: Node | None = None
        try:
            self.stack.start(list(self.services), env, extra)
            self.node = Node("fuzzer", self.bus)
            if not self.node.clock.wait_for_sim(start_timeout_s):
                raise BusError(f"the sim did not start; logs in {self.log_dir}")
            want = set(self.players)
            end = time.monotonic() + start_timeout_s
            while not want <= set(self.node.live_services()):
                if time.monotonic() > end:
                    raise BusError(f"not alive: {sorted(want - set(self.node.live_services()))}; "
                                       f"logs in {self.log_dir}")
                time.sleep(0.3)
        except BaseException:
            self.close()
            raise

    @property
    def players(self) -> list[str]:
        """The services with a liveliness token (all but the router)."""
        return [s for s in self.services if s != "router"]

    def pid(self, name: str) -> int:
        r = self.stack.find(name)
        if r is None:
            raise KeyError(f"{name} is not in this cell ({', '.join(self.services)})")
        return r.popen.pid

    def alive(self) -> dict[str, bool]:
        return self.stack.alive()

    def exit_codes(self) -> dict[str, int | None]:
        return {r.name: r.popen.poll() for r in self.stack.running}

    def peak_rss_mb(self, name: str = "sim") -> float:
        """VmHWM of a service's process (the bridge by default), MB."""
        return peak_rss_mb(self.pid(name))

    def close(self) -> dict[str, int]:
        if self.node is not None:
            self.node.close()
            self.node = None
        return self.stack.stop()

    def __enter__(self) -> "FuzzCell":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class FuzzReport(NamedTuple):
    """What :func:`run_fuzz` sent and found.

    inputs: samples and queries sent; crashes: services that died or lost their token plus caught
    exceptions (``crashed`` says which); per_target / per_kind: inputs by row and by kind;
    rejects: per target, the reject codes (the payload's decode failure, the bridge's refusal code
    on ``command_result``, a query's error); counted: per service, the delta of its reject and
    refusal counters in its ServiceStatus; expected: per service, the rejects the fuzzer's own
    decoding predicts; uncounted: ``service: code seen < expected``; unanswered: queries without a
    reply; ok_on_non_finite: queries with a NaN / inf number answered OK; limit_violations: values
    outside the limits the bridge published; joint_states: bridge joint states checked;
    bridge_peak_rss_mb: the sim's VmHWM at the end; checkpoints: what each check during the
    campaign found (``inputs`` sent by then, ``wall_s``, its ``crashed``, ``uncounted``,
    ``unanswered`` and ``limit_violations`` counts); targets: the rows fuzzed (per arm).
    """

    inputs: int
    examples: int
    crashes: int
    crashed: list[str]
    per_target: dict[str, int]
    per_kind: dict[str, int]
    rejects: dict[str, dict[str, int]]
    counted: dict[str, dict[str, int]]
    expected: dict[str, dict[str, int]]
    uncounted: list[str]
    unanswered: list[str]
    ok_on_non_finite: list[str]
    limit_violations: list[str]
    joint_states: int
    bridge_peak_rss_mb: float
    wall_s: float
    checkpoints: list[dict[str, Any]]
    targets: int

    def summary(self) -> dict[str, Any]:
        """The report as plain JSON-able data."""
        return {k: v for k, v in self._asdict().items()}


def _classify(payload: bytes, encoding: str, cls: type[Message]) -> tuple[str, Message | None]:
    """What the receiving node will do with a sample: ``("ok", msg)`` or ``(reject code, None)``."""
    try:
        return "ok", decode(payload, encoding, cls)
    except DecodeFailure as exc:
        return exc.code, None


def _non_finite(msg: Message) -> bool:
    """True if any float field anywhere in ``msg`` is NaN or infinite."""
    for fd, value in msg.ListFields():
        vals = value if fd.is_repeated else [value]
        for v in vals:
            if isinstance(v, Message):
                if _non_finite(v):
                    return True
            elif isinstance(v, float) and not math.isfinite(v):
                return True
    return False


def _reply_code(reply: Message) -> str:
    """A typed reply's verdict: ``ok`` or its error code's name."""
    names = reply.DESCRIPTOR.fields_by_name
    if "code" in names and names["code"].enum_type is not None:
        code = int(getattr(reply, "code"))
        if code != 0:
            return str(names["code"].enum_type.values_by_number[code].name) if code in \
                names["code"].enum_type.values_by_number else f"code_{code}"
        if "ok" not in names and "granted" not in names:
            return "ok"
    for flag in ("ok", "granted"):
        if flag in names:
            return "ok" if getattr(reply, flag) else f"not_{flag}"
    return "ok"


class _Driver:
    """Sends cases and keeps the books (one per :func:`run_fuzz`)."""

    def __init__(self, cell: FuzzCell, node: Node, tgts: list[Target], query_timeout_s: float) -> None:
        self.cell = cell
        self.node = node
        self.targets = tgts
        self.query_timeout_s = query_timeout_s
        self.inputs = 0
        self.examples = 0
        self.per_target: dict[str, int] = {}
        self.per_kind: dict[str, int] = {}
        self.rejects: dict[str, dict[str, int]] = {}
        self.expected: dict[str, dict[str, int]] = {}
        self.unanswered: list[str] = []
        self.ok_on_non_finite: list[str] = []
        #: (arm, command id, target name (kind)) of every decodable command sent, in order
        self.cids: list[tuple[str, int, str]] = []
        self.cids_checked = 0
        self._ids = itertools.count(2**62)
        self.leases: dict[str, str] = {}
        self.results = {a: _Results(node, a) for a in cell.arms}

    def next_id(self) -> int:
        return next(self._ids)

    def lease_of(self, arm: str | None) -> Callable[[], str]:
        """The lease id of ``arm`` as the case strategies read it ("" for none)."""
        def lease() -> str:
            return self.leases.get(arm or "", "")
        return lease

    def take_leases(self) -> None:
        """Take each arm's lease over (as this node's service), so fuzzed commands reach the limit checks."""
        for arm in self.cell.arms:
            req = robot_pb2.LeaseRequest(action=robot_pb2.LeaseRequest.TAKEOVER, holder=self.node.service)
            try:
                rep = self.node.query(keys.LEASE, req, robot_pb2.LeaseReply, arm=arm, timeout_s=5.0)
            except BusError:
                continue  # a bridge without a lease takes commands without one
            self.leases[arm] = rep.lease_id if rep.granted else ""

    def release_leases(self) -> None:
        for arm, lease in self.leases.items():
            if not lease:
                continue
            req = robot_pb2.LeaseRequest(action=robot_pb2.LeaseRequest.RELEASE, holder=self.node.service)
            try:
                self.node.query(keys.LEASE, req, robot_pb2.LeaseReply, arm=arm, timeout_s=5.0)
            except BusError:
                pass

    def _bump(self, book: dict[str, dict[str, int]], a: str, b: str, n: int = 1) -> None:
        row = book.setdefault(a, {})
        row[b] = row.get(b, 0) + n

    def send(self, t: Target, case: Case) -> None:
        self.examples += 1
        self.per_kind[case.kind] = self.per_kind.get(case.kind, 0) + 1
        for payload, enc in case.samples:
            self.inputs += 1
            self.per_target[t.name] = self.per_target.get(t.name, 0) + 1
            encoding = zenoh.Encoding(enc)
            code, msg = _classify(payload, str(encoding), t.cls)
            if code != "ok":
                self._bump(self.rejects, t.name, code)
                for c in t.consumers:
                    self._bump(self.expected, c, code)
            if t.kind == "query":
                self._query(t, payload, encoding, code, msg)
                continue
            # BLOCK, not Zenoh's default DROP: a sample the router dropped would be an uncounted reject
            self.node.session.put(t.key, payload, encoding=encoding, attachment=FUZZ_ATTACHMENT,
                                  congestion_control=zenoh.CongestionControl.BLOCK)
            if msg is not None and t.kind == "sub" and t.arm is not None and \
                    "command_id" in msg.DESCRIPTOR.fields_by_name:
                self.cids.append((t.arm, int(getattr(msg, "command_id")), f"{t.name} ({case.kind})"))

    def _query(self, t: Target, payload: bytes, encoding: zenoh.Encoding, code: str, req: Message | None) -> None:
        answered = False
        verdict = ""
        for reply in self.node.session.get(t.key, payload=payload, encoding=encoding, attachment=FUZZ_ATTACHMENT,
                                           timeout=self.query_timeout_s):
            answered = True
            if reply.ok is not None and t.reply_cls is not None:
                rc, resp = _classify(reply.ok.payload.to_bytes(), str(reply.ok.encoding), t.reply_cls)
                verdict = _reply_code(resp) if resp is not None else f"reply_{rc}"
            elif reply.err is not None:
                verdict = reply.err.payload.to_string().split(":", 1)[0] or "error"
            else:
                verdict = "error"
        if not answered:
            if t.consumers:  # someone should have answered
                self.unanswered.append(f"{t.name}: no reply within {self.query_timeout_s} s ({code})")
            return
        if code != "ok" and verdict != code:
            self.unanswered.append(f"{t.name}: a {code} request answered {verdict!r}, not with its code")
        if verdict != "ok" and code == "ok":
            self._bump(self.rejects, t.name, verdict)
        if code == "ok" and verdict == "ok" and req is not None and _non_finite(req) and \
                len(self.ok_on_non_finite) < 50:
            self.ok_on_non_finite.append(f"{t.name}: {req}".replace("\n", " ")[:400])

    def bridge_refusals(self, upto: int) -> None:
        """Attribute the bridge's refusals (by command id) to the command rows, for the commands sent
        before the ``upto``-th (those not attributed yet); a command the bridge took in (it decoded)
        but never answered is unanswered (a stream answers only its first target)."""
        bridged = "sim" in self.cell.players
        for arm, cid, label in self.cids[self.cids_checked:upto]:
            got = self.results[arm].get(cid)
            if not got and bridged and not label.startswith("joint_stream"):
                self.unanswered.append(f"{label}: command {cid} got no command_result")
            for r in got:
                if not r.accepted:
                    self._bump(self.rejects, label.split(" ")[0], robot_pb2.RefusalCode.Name(r.code))
        self.cids_checked = max(self.cids_checked, upto)

    def close(self) -> None:
        for r in self.results.values():
            r.close()


def run_fuzz(cell: FuzzCell | None = None, *, inputs: int = 10_000, checks: int = 5, batch: int = 0, seed: int = 0,
             rows: Sequence[str] | None = None, query_timeout_s: float = 15.0, settle_s: float = 2.5,
             services: Sequence[str] | None = None, take_lease: bool = True) -> FuzzReport:
    """Fuzz a running cell (or a new :class:`FuzzCell` of ``services``, stopped afterwards).

    Sends at least ``inputs`` samples and queries (a ``sequence`` example sends several) in rounds:
    each round gives every target of ``rows`` (default: every row of :func:`targets` for each arm
    of the cell) the same number of hypothesis examples, ``batch`` (default: sized so that the
    campaign takes about ``checks`` rounds, at least :data:`MIN_BATCH`), and ends with a check (every process alive with its token, no caught
    exception, every reject counted, every query and command answered, nothing outside the
    limits; :attr:`FuzzReport.checkpoints`). A process gone ends the campaign at that check. The
    last check waits ``settle_s`` first. Deterministic for a seed. take_lease: take each arm's
    lease over from its holder (the strategy) first, so that most commands carry it and their
    values reach the bridge's limit checks (released at the end).
    """
    own = cell is None
    c = cell if cell is not None else FuzzCell(services)
    try:
        return _Campaign(c, rows, query_timeout_s, take_lease).run(inputs, checks, batch, seed, settle_s)
    finally:
        if own:
            c.close()


def fuzz_counts(inputs: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """A fresh cell fuzzed (:func:`run_fuzz`) with ``inputs`` inputs, as plain data: ``inputs``,
    ``crashes`` and the rest of the :class:`FuzzReport` (``pickbus bench faults`` takes its
    ``fuzz_inputs`` / ``fuzz_crashes``)."""
    return run_fuzz(inputs=inputs, seed=seed).summary()


def _driving(driver: "_Driver", t: Target, cases: st.SearchStrategy[Case], n: int, seed: int) -> Callable[[], None]:
    """A hypothesis-driven function sending ``n`` examples of ``cases`` to ``t``, from ``seed``."""

    @hyp_seed(seed)
    @settings(max_examples=n, database=None, deadline=None, derandomize=False, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck), report_multiple_bugs=False)
    @given(cases)
    def drive(case: Case) -> None:
        driver.send(t, case)

    return drive


def _kind_in(kinds: tuple[str, ...]) -> Callable[[Case], bool]:
    def ok(case: Case) -> bool:
        return case.kind in kinds
    return ok


#: Inputs per example, about (a ``sequence`` example sends 3 to 9): sizes the rounds.
_INPUTS_PER_EXAMPLE = 1.9
#: The fewest examples a target gets in one hypothesis run by default (each run's first example is
#: the simplest one, so small runs would send mostly that).
MIN_BATCH = 20


class _Campaign:
    """One :func:`run_fuzz`: the monitors, the driver, the rounds and their checks."""

    def __init__(self, cell: FuzzCell, rows: Sequence[str] | None, query_timeout_s: float, take_lease: bool) -> None:
        node = cell.node
        if node is None:
            raise BusError("the fuzz cell is closed")
        self.cell = cell
        self.t0 = time.monotonic()
        self.tgts = [t for t in targets(cell.cell, cell.arms, cell.players) if rows is None or t.row in rows]
        self.watched = list(cell.players) + [f"robot/{a}" for a in cell.arms if "sim" in cell.players]
        self.statuses = _Statuses(node)
        self.safety = [SafetyMonitor(node, a, cell.model) for a in cell.arms]
        self.gone: list[str] = []
        self.alive_watch = node.watch_alive("*", self._on_alive)
        self.driver = _Driver(cell, node, self.tgts, query_timeout_s)
        self.take_lease = take_lease
        self.before: dict[str, dict[str, int]] = {}
        self.counted: dict[str, dict[str, int]] = {}
        self.crash_counts: dict[tuple[str, str], int] = {}
        self.crashed: list[str] = []
        self.uncounted: list[str] = []
        self.checkpoints: list[dict[str, Any]] = []

    def _on_alive(self, name: str, up: bool) -> None:
        if not up and name in self.cell.players:
            self.gone.append(f"{name} lost its liveliness token")

    def run(self, inputs: int, checks: int, batch: int, seed: int, settle_s: float) -> FuzzReport:
        d = self.driver
        try:
            self.before = self.statuses.counters_after(self.watched, time.monotonic() - 10.0, 15.0)
            if self.take_lease:
                d.take_leases()
            others = pickbus_types()
            cases = []
            for t in self.tgts:
                cs = case_strategy(t.cls, others, model=self.cell.model, command_ids=d.next_id, lease=d.lease_of(t.arm))
                allowed = ROW_KINDS.get(t.row)
                cases.append(cs if allowed is None else cs.filter(_kind_in(allowed)))
            # every target gets its share in every round: none is left out by chance
            per_round = batch if batch > 0 else max(MIN_BATCH, math.ceil(
                inputs / (_INPUTS_PER_EXAMPLE * max(1, len(self.tgts)) * max(1, checks))))
            rnd = 0
            cids_at_last_check = 0
            while True:
                for i, t in enumerate(self.tgts):
                    _driving(d, t, cases[i], per_round, seed * 100_000 + rnd * 1000 + i)()
                rnd += 1
                done = d.inputs >= inputs
                # commands of the rounds before this one have had a round to be answered; at the end, all
                upto = len(d.cids) if done else cids_at_last_check
                cids_at_last_check = len(d.cids)
                dead = self.check(settle_s if done else 1.0, upto, final=done)
                if done or dead:
                    break
            return self.report()
        finally:
            d.release_leases()
            d.close()
            for m in self.safety:
                m.close()
            self.statuses.close()
            undeclare: Callable[[], Any] | None = getattr(self.alive_watch, "undeclare", None)
            if undeclare is not None:
                undeclare()

    def check(self, settle_s: float, cids_upto: int, final: bool) -> bool:
        """Check the cell after the inputs so far; record a checkpoint. True if a process is gone."""
        d = self.driver
        t_end = time.monotonic()
        time.sleep(settle_s)
        d.bridge_refusals(cids_upto)
        dead = list(self.gone) + [f"{n} exited (code {code})" for n, code in self.cell.exit_codes().items()
                                  if code is not None]
        reported = self._count(t_end + min(settle_s, 1.2), 15.0 if final else 6.0, dead)
        crashed = dead + [f"{name}: {k} +{n} (a caught exception; see its log)"
                          for (name, k), n in self.crash_counts.items()]
        crashed += [f"{name} published no status after the fuzzing" for name in self.watched
                    if name not in reported and not any(x.startswith(name) for x in crashed)]
        self.crashed = crashed
        violations = sum(len(m.violations) for m in self.safety)
        self.checkpoints.append({"inputs": d.inputs, "wall_s": round(time.monotonic() - self.t0, 1),
                                 "crashed": len(crashed), "uncounted": len(self.uncounted),
                                 "unanswered": len(d.unanswered), "limit_violations": violations})
        return bool(dead)

    def _count(self, t_min: float, timeout_s: float, dead: list[str]) -> set[str]:
        """The counter deltas since the start from statuses received after ``t_min``, until every
        reject the fuzzer expects is counted (a busy service may count late) or ``timeout_s``; the
        services that published a status meanwhile."""
        d = self.driver
        end = time.monotonic() + timeout_s
        reported: set[str] = set()
        while True:
            after = self.statuses.counters_after(self.watched, t_min, max(0.0, end - time.monotonic()))
            reported |= set(after)
            for name, a in after.items():
                b = self.before.get(name, {})
                self.counted[name] = {k: a[k] - b.get(k, 0) for k in a if a[k] != b.get(k, 0) and
                                      (k in REJECT_CODES or k in CRASH_COUNTERS or k.startswith("refused") or
                                       "rejected" in k)}
                for k in CRASH_COUNTERS:
                    n = self.counted[name].get(k, 0)
                    if n > 0:
                        self.crash_counts[(name, k)] = max(n, self.crash_counts.get((name, k), 0))
            self.uncounted = [f"{svc}: {code} counted {self.counted.get(svc, {}).get(code, 0)} < {n} sent"
                              for svc, codes in d.expected.items() for code, n in codes.items()
                              if svc in self.counted and self.counted[svc].get(code, 0) < n]
            if (not self.uncounted and reported >= set(self.watched)) or time.monotonic() >= end or dead:
                return reported
            t_min = time.monotonic()

    def report(self) -> FuzzReport:
        d = self.driver
        return FuzzReport(
            inputs=d.inputs, examples=d.examples, crashes=len(self.crashed), crashed=self.crashed,
            per_target=d.per_target, per_kind=d.per_kind, rejects=d.rejects, counted=self.counted,
            expected=d.expected, uncounted=self.uncounted, unanswered=d.unanswered,
            ok_on_non_finite=d.ok_on_non_finite, limit_violations=[v for m in self.safety for v in m.violations],
            joint_states=sum(m.samples for m in self.safety), bridge_peak_rss_mb=round(self.cell.peak_rss_mb("sim"), 1),
            wall_s=round(time.monotonic() - self.t0, 1), checkpoints=self.checkpoints, targets=len(self.tgts))
