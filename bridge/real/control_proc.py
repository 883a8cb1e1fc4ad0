"""The 1 kHz control loop in its own process, so neither bus latency nor the GIL reaches it.

pylibfranka holds the GIL while ``readOnce`` waits for the robot's next state, and the bus side of
the gateway (Zenoh callbacks, checks, 500 Hz publishing) needs the GIL too: in one interpreter each
delays the other. Here the loop runs in a child process (``spawn``) that owns the libfranka
connection, the jerk-limited tracker and the goals it has been given; each cycle it does only the
control step: read the state, take goals from its pipe (non-blocking), watchdog a stream, check a
guarded trajectory's contact (:mod:`bridge.guard`), tick the tracker, write the reference,
and put the state into shared memory.

Between the processes:

- goals (checked and prepared by the channel's intake thread) go parent -> child over a pipe,
  with ``recover`` and ``quit``; the child answers phase changes (``running``, ``fault``,
  ``recovering``, ``idle``) and recovery results on the same pipe;
- the state goes child -> parent through shared memory under a sequence lock: stamp (wall ns: the
  bus clock of a real cell), q, dq, tau_ext (7 each), the reference, the tracker's command id,
  phase, progress, time left and goal, a guard's stop (cause, readings, stamp), and the counters
  ``cycles``, ``missed_cycles``, ``reference_clipped``, ``stream_watchdog``, ``guard_stops``;
- after every state it writes, the child puts one byte on a wake pipe (non-blocking: a full pipe
  drops it), so the parent's publisher blocks until a fresh state is there instead of polling: a
  joint state goes on the bus within microseconds of the robot's, not up to a publishing period late.

The child asks for SCHED_FIFO at ``rt_priority`` (:func:`pickbus.sched.raise_priority`: falls back
quietly where not permitted) and reports what it got with ``connected``.

:class:`ControlProcess` is the parent's handle; :func:`control_main` the child.
"""

from __future__ import annotations

import dataclasses
import multiprocessing
import os
import select
import time
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from pickbus import faults
from bridge.arm_channel import STREAM_TIMEOUT_NS, Goal
from bridge.interface import Action, RobotSpec, Vec
from bridge.real.config import GatewayConfig
from pickbus.sched import raise_priority
from bridge.tracker import TrackerState, TrajectoryTracker

__all__ = ["ControlProcess", "control_main", "SharedState", "REFLEX"]

REFLEX = faults.point("gateway.reflex", "the next motion a command starts ends in a reflex: control stops and the "
                                        "gateway goes to fault until a recover command (as after a robot's reflex)")

# int64 slots
_SEQ, _STAMP, _CID, _PHASE, _CYCLES, _MISSED, _CLIPPED, _WATCHDOG, _MODE, _CAUSE, _CSTAMP, _GUARD_STOPS = range(12)
_N_INT = 12
# float64 slots
_Q, _DQ, _TAU, _REF, _GOAL = 0, 7, 14, 21, 28
_PROGRESS, _REMAINING, _ACTIVE, _CFORCE, _CLAG = 35, 36, 37, 38, 39
_N_DBL = 40
#: robot modes by code (libfranka's RobotMode names; index in the shared state)
MODES = ("unknown", "kOther", "kIdle", "kMove", "kGuiding", "kReflex", "kUserStopped", "kAutomaticErrorRecovery")


class SharedState:
    """The child's latest state in shared memory (``ints`` int64, ``dbls`` float64), sequence-locked."""

    def __init__(self, ints: Any, dbls: Any, wake_fd: int = -1) -> None:
        self.ints = ints
        self.dbls = dbls
        self.wake_fd = wake_fd          # the writer's end of the wake pipe (-1: none)

    @classmethod
    def create(cls, ctx: Any) -> "SharedState":
        return cls(ctx.RawArray("q", _N_INT), ctx.RawArray("d", _N_DBL))

    def write(self, stamp_ns: int, q: Vec, dq: Vec, tau: Vec, ref: Vec, st: TrackerState | None, active: bool,
              mode: str) -> None:
        i, d = self.ints, self.dbls
        i[_SEQ] += 1                   # odd: writing
        i[_STAMP] = stamp_ns
        d[_Q:_Q + 7] = q.tolist()
        d[_DQ:_DQ + 7] = dq.tolist()
        d[_TAU:_TAU + 7] = tau.tolist()
        d[_REF:_REF + 7] = ref.tolist()
        if st is not None:
            i[_CID], i[_PHASE] = st.command_id, st.phase
            i[_CAUSE], i[_CSTAMP] = st.stop_cause, st.contact_stamp_ns
            d[_GOAL:_GOAL + 7] = st.goal.tolist()
            d[_PROGRESS], d[_REMAINING] = st.progress, st.time_remaining_s
            d[_CFORCE], d[_CLAG] = st.contact_force_z_n, st.contact_lag_m
        d[_ACTIVE] = 1.0 if active else 0.0
        i[_MODE] = MODES.index(mode) if mode in MODES else 0
        i[_SEQ] += 1                   # even: consistent
        if self.wake_fd >= 0:
            try:
                os.write(self.wake_fd, b"\x01")
            except (BlockingIOError, BrokenPipeError):   # the reader is behind (it drains) or gone
                pass

    def count(self, slot: int, n: int = 1) -> None:
        self.ints[slot] += n

    def read(self) -> tuple[list[int], list[float]]:
        """A consistent copy (ints, dbls); retries while the child is writing."""
        for _ in range(1000):
            s0 = self.ints[_SEQ]
            if s0 % 2 == 0:
                ints, dbls = self.ints[:], self.dbls[:]
                if self.ints[_SEQ] == s0:
                    return ints, dbls
            time.sleep(0)
        return self.ints[:], self.dbls[:]


def _apply(tracker: TrajectoryTracker, g: Goal) -> None:
    """A checked goal into the tracker (the child's copy of ArmChannel._apply, without the gripper)."""
    if g.kind == "target" and g.values is not None:
        tracker.set_target(g.values, g.command_id, g.scale)
    elif g.kind == "trajectory" and g.points is not None:
        tracker.start_prepared(g.points, g.command_id, g.guard)
    elif g.kind == "stop":
        tracker.stop(g.command_id)
    elif g.kind == "stream_position" and g.values is not None:
        tracker.stream_position(g.values, g.command_id)
    elif g.kind == "stream_velocity" and g.values is not None:
        tracker.stream_velocity(g.values, g.command_id)


def control_main(cfg: GatewayConfig, spec: RobotSpec, conn: Connection, ints: Any, dbls: Any,
                 wake: Connection | None = None) -> None:
    """The child: connect, then control cycles, faults, recovery and reconnection until ``quit``."""
    from bridge.real.robot import FrankaRobot, RobotFault

    sched = raise_priority(cfg.rt_priority)
    wake_fd = -1
    if wake is not None:
        wake_fd = wake.fileno()
        os.set_blocking(wake_fd, False)
    shm = SharedState(ints, dbls, wake_fd)
    robot = FrankaRobot(dataclasses.replace(cfg, gripper=False), spec, "control")
    t0 = time.monotonic()
    try:
        robot.connect()
        obs = robot.observe()
    except RobotFault as e:
        conn.send(("error", str(e)))
        return
    conn.send(("connected", time.monotonic() - t0, sched))
    tracker = TrajectoryTracker(spec, obs.q)
    shm.write(obs.stamp_ns, obs.q, obs.dq, obs.tau_ext, obs.q, tracker.state(obs.q), False, obs.robot_mode)
    period = spec.control_period_s
    quit_ = False
    fault = ""

    def inbox() -> list[Any]:
        out = []
        while conn.poll():
            out.append(conn.recv())
        return out

    while not quit_:
        if fault:   # read the state at ~100 Hz, recover when asked, reconnect after a lost connection
            for msg in inbox():
                if msg[0] == "quit":
                    quit_ = True
                elif msg[0] == "recover":
                    conn.send(("phase", "recovering", "recover command: libfranka automatic error recovery"))
                    try:
                        robot.recover()
                    except RobotFault as e:
                        conn.send(("recovered", False, f"recovery failed: {e}"))
                        conn.send(("phase", "fault", f"recovery failed: {e}"))
                        continue
                    fault = ""
                    conn.send(("recovered", True, "recovered"))
            if quit_ or not fault:
                continue
            try:
                o = robot.observe()
                tracker.hold(o.q)
                shm.write(o.stamp_ns, o.q, o.dq, o.tau_ext, o.q, tracker.state(o.q), False, o.robot_mode)
            except RobotFault as e:
                robot.disconnect()
                time.sleep(1.0)
                try:
                    robot.connect()
                    robot.observe()
                except RobotFault:
                    continue
                fault = ""
                conn.send(("phase", "idle", f"reconnected after: {e}"))
                continue
            time.sleep(0.01)
            continue
        try:
            robot.start_control()
            o = robot.observe()
            tracker.hold(robot.q_d)
            for msg in inbox():   # goals from before control started are stale
                quit_ = quit_ or msg[0] == "quit"
            conn.send(("phase", "running", f"joint-position control ({cfg.control_mode}), own process"))
            moving = False
            stream_id, stream_last = 0, 0
            n = 0
            while not quit_:
                o = robot.observe()
                for msg in inbox() if conn.poll() else ():
                    if msg[0] == "goal":
                        g: Goal = msg[1]
                        stream = g.kind.startswith("stream")
                        stream_id = g.command_id if stream else 0
                        _apply(tracker, g)
                        if stream:
                            stream_last = o.stamp_ns
                    elif msg[0] == "quit":
                        quit_ = True
                    elif msg[0] == "recover":
                        conn.send(("recovered", True, "nothing to recover: running"))
                if stream_id and o.stamp_ns - stream_last > STREAM_TIMEOUT_NS:
                    tracker.stop(stream_id)
                    stream_id = 0
                    shm.count(_WATCHDOG)
                trip = tracker.check_contact(o.stamp_ns, o.q, o.tau_ext)
                if trip is not None:
                    shm.count(_GUARD_STOPS)
                q_ref = tracker.tick()
                applied = robot.send_action(Action(q_ref=q_ref))
                if applied.clipped:
                    shm.count(_CLIPPED)
                shm.count(_CYCLES)
                late = robot.last_period_s
                if late > 1.5 * period:
                    shm.count(_MISSED, int(round(late / period)) - 1)
                n += 1
                # 50 Hz (the motion state's rate), and a guard's stop at once
                st = tracker.state(o.q) if n % 20 == 0 or trip is not None else None
                shm.write(o.stamp_ns, o.q, o.dq, o.tau_ext, applied.q_ref, st, tracker.active, o.robot_mode)
                if tracker.active != moving:
                    moving = tracker.active
                    if moving and REFLEX.fire():
                        robot.stop_control()
                        raise RobotFault("reflex", "injected reflex (fault point gateway.reflex)")
        except RobotFault as e:
            robot.fault(str(e))
            fault = str(e)
            conn.send(("phase", "fault", str(e)))
    robot.disconnect()


class ControlProcess:
    """The parent's handle on the control process: start, goals, recovery, the shared state."""

    def __init__(self, cfg: GatewayConfig, spec: RobotSpec) -> None:
        ctx = multiprocessing.get_context("spawn")
        self.shm = SharedState.create(ctx)
        self.conn, child = ctx.Pipe()
        self._wake_r, wake_w = ctx.Pipe(duplex=False)
        self.proc = ctx.Process(target=control_main, args=(cfg, spec, child, self.shm.ints, self.shm.dbls, wake_w),
                                name="franka-control", daemon=True)
        self.proc.start()
        wake_w.close()   # the child has its own copy
        self._wake_fd = self._wake_r.fileno()
        os.set_blocking(self._wake_fd, False)
        #: the child's scheduling (``SCHED_FIFO 80``, ``nice -10 (...)``, ``default (...)``)
        self.scheduling = ""

    def wait_connected(self, timeout_s: float = 30.0) -> tuple[bool, str | float]:
        """(True, seconds to connect) or (False, why)."""
        if not self.conn.poll(timeout_s):
            return False, f"the control process did not answer within {timeout_s:g} s"
        kind, value, *rest = self.conn.recv()
        if kind == "connected":
            self.scheduling = str(rest[0]) if rest else ""
            return True, float(value)
        return False, str(value)

    def wait_state(self, timeout_s: float) -> bool:
        """Block until the child wrote a new state (its wake byte) or ``timeout_s`` passed; True if
        one came. Drains the pipe: several states since the last call count as one wake."""
        try:
            ready, _, _ = select.select([self._wake_fd], [], [], max(0.0, timeout_s))
        except (OSError, ValueError):   # closed
            return False
        if not ready:
            return False
        try:
            data = os.read(self._wake_fd, 4096)
        except BlockingIOError:
            return False
        except OSError:
            return False
        if not data:   # the child is gone (EOF): do not spin on a readable, empty pipe
            time.sleep(max(0.0, timeout_s))
            return False
        return True

    def send(self, *msg: Any) -> None:
        self.conn.send(msg)

    def events(self) -> list[Any]:
        out = []
        try:
            while self.conn.poll():
                out.append(self.conn.recv())
        except (EOFError, OSError):
            out.append(("phase", "fault", "the control process is gone"))
        return out

    def state(self) -> tuple[int, Vec, Vec, Vec, Vec, TrackerState, bool, str, dict[str, int]]:
        """stamp ns, q, dq, tau_ext, reference, tracker state, active, robot mode, counters."""
        i, d = self.shm.read()
        a = np.asarray(d)
        st = TrackerState(int(i[_CID]), int(i[_PHASE]), float(a[_PROGRESS]), float(a[_REMAINING]),  # type: ignore[arg-type]
                          a[_GOAL:_GOAL + 7].copy(), int(i[_CAUSE]), float(a[_CFORCE]),  # type: ignore[arg-type]
                          float(a[_CLAG]), int(i[_CSTAMP]))
        counters = {"cycles": i[_CYCLES], "missed_cycles": i[_MISSED], "reference_clipped": i[_CLIPPED],
                    "stream_watchdog": i[_WATCHDOG], "guard_stops": i[_GUARD_STOPS]}
        return (int(i[_STAMP]), a[_Q:_Q + 7].copy(), a[_DQ:_DQ + 7].copy(), a[_TAU:_TAU + 7].copy(),
                a[_REF:_REF + 7].copy(), st, bool(a[_ACTIVE] > 0.5), MODES[int(i[_MODE])], counters)

    def close(self, timeout_s: float = 5.0) -> None:
        try:
            self.conn.send(("quit",))
        except OSError:   # already gone
            pass
        self.proc.join(timeout_s)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(timeout_s)
        self._wake_r.close()
