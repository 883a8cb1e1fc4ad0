"""Property-based fuzzing of every bus input of a running cell (tests and ``pickbus bench fuzz``).

:class:`FuzzCell` starts real services as processes on a private router (the compose graph through
:class:`pickbus.launch.Stack`: router, sim, kinematics, gripper, perception, strategy, referee,
recorder, the Foxglove view). :func:`pickbus.testing.fuzz_run.run_fuzz` then sends hypothesis-generated bad input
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

import math
import os
import struct
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import zenoh
from google.protobuf.message import Message
from hypothesis import strategies as st

from pickbus.bus import keys, wire
from pickbus.bus.codec import DecodeFailure, decode
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.errors import BusError, ConfigError
from pickbus.kin.panda import PandaModel
from pickbus.launch import Stack, load_graph
from pickbus.testing.alive import wait_alive
from pickbus.v1 import common_pb2, robot_pb2
from pickbus.world.config import load_world

__all__ = ["FuzzCell", "FuzzReport", "Target", "targets", "FUZZ_ATTACHMENT", "DEFAULT_SERVICES", "CONSUMERS",
           "SafetyMonitor", "Statuses", "Results", "peak_rss_mb", "trajectory_bytes", "CRASH_COUNTERS", "REJECT_CODES",
           "ROW_KINDS"]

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


class Statuses:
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


class Results:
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

    def ids(self) -> list[int]:
        """Every command id answered since this was made."""
        with self._lock:
            return list(self.by_id)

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
            live = wait_alive(self.node, want, timeout_s=start_timeout_s)
            if not want <= set(live):
                raise BusError(f"not alive: {sorted(want - set(live))}; logs in {self.log_dir}")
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
