"""The script's one bus session: the node, the arm, the start gate (ENTER) and the lease token.

One :class:`CourseSession` per process (:func:`session`), made on first use from the environment
(``PICKBUS_ROUTER``, ``PICKBUS_CELL`` and the ``team`` parameter, :mod:`pickbus.course.params`).
Its node is named ``strategy-<team>`` but declares no liveliness token at first: the sim holds sim
time at 0 until ``strategy-<team>`` is alive (the start barrier) and treats that token as the arm's
lease. :meth:`CourseSession.start` (the script's "Press ENTER" prompt) declares the token, waits
for sim time to run, then runs what the script asked for before the start (:meth:`defer`): in the
course the arm goes to its start position before ENTER; here the world is held until ENTER, so
that move runs first thing after it, in match time.

Kept for the course classes: the joint-state history (stamped ``q``, ``dq``, ``tau_ext``; the
joint state at an image's stamp gives a detection's camera frame), the newest gripper and motion
states, the perception client and the streaming-command publisher.
"""

from __future__ import annotations

import bisect
import collections
import os
import sys
import threading
import time
import traceback
import typing
from typing import Any, Callable, NamedTuple, TypeVar

import numpy as np
from google.protobuf.message import Message

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.keys import KeySpec
from pickbus.bus.node import Node, Subscriber
from pickbus.client import Arm, Detections, LeaseError
from pickbus.course import CourseError
from pickbus.course.params import params
from pickbus.errors import BusTimeout
from pickbus.geometry import FloatArray
from pickbus.kin.panda import PandaModel
from pickbus.v1 import common_pb2, robot_pb2 as R
from pickbus.world.config import WorldConfig, load_world

__all__ = ["CourseSession", "JointSample", "JointHistory", "session", "install", "current", "note"]

M = TypeVar("M", bound=Message)

#: how much joint-state history is kept, samples (3 s at 500 Hz)
HISTORY = 1500
#: on_state_callback rate, Hz of bus time (the joint state itself comes at 500 Hz)
STATE_CALLBACK_HZ = 100.0


def note(text: str) -> None:
    """A line from the course layer to the script's output (stderr, prefixed)."""
    print(f"[pickbus] {text}", file=sys.stderr, flush=True)


class JointSample(NamedTuple):
    stamp_ns: int        # bus time of the reading
    q: FloatArray        # rad (7,)
    dq: FloatArray       # rad/s (7,)
    tau: FloatArray      # N m (7,): estimated external torque (zeros where unknown)


class JointHistory:
    """Stamped joint states, oldest first (thread-safe)."""

    def __init__(self, maxlen: int = HISTORY) -> None:
        self._lock = threading.Lock()
        self._stamps: collections.deque[int] = collections.deque(maxlen=maxlen)
        self._samples: collections.deque[JointSample] = collections.deque(maxlen=maxlen)

    def add(self, s: JointSample) -> None:
        with self._lock:
            if self._stamps and s.stamp_ns < self._stamps[-1]:  # a sim restarted from 0: start over
                self._stamps.clear()
                self._samples.clear()
            self._stamps.append(s.stamp_ns)
            self._samples.append(s)

    def latest(self) -> JointSample | None:
        with self._lock:
            return self._samples[-1] if self._samples else None

    def q_at(self, stamp_s: float) -> FloatArray | None:
        """``q`` at bus time ``stamp_s``, interpolated between the two readings around it (the
        oldest or newest reading outside the kept span); None before any reading."""
        t = int(round(stamp_s * 1e9))
        with self._lock:
            if not self._samples:
                return None
            stamps = list(self._stamps)
            i = bisect.bisect_left(stamps, t)
            if i <= 0:
                return self._samples[0].q.copy()
            if i >= len(stamps):
                return self._samples[-1].q.copy()
            a, b = self._samples[i - 1], self._samples[i]
        span = b.stamp_ns - a.stamp_ns
        w = 0.0 if span <= 0 else (t - a.stamp_ns) / span
        return np.asarray(a.q + w * (b.q - a.q))


class CourseSession:
    """The bus side of one course script (see the module doc). ``started``: skip the start gate
    (a world already running, e.g. in tests)."""

    def __init__(self, team: str, config: BusConfig | None = None, *, started: bool = False,
                 node_name: str | None = None, world: WorldConfig | None = None) -> None:
        if team not in keys.ARMS:
            raise CourseError(f"team {team!r}: valid teams are {', '.join(keys.ARMS)}")
        self.team = team
        self.world = world or load_world()
        self.model = PandaModel.from_world(self.world)
        self.node = Node(node_name or f"strategy-{team}", config or BusConfig.from_env(), liveliness=False)
        self.arm = Arm(self.node, team)
        self.history = JointHistory()
        self.detections = Detections(self.node, team)
        self._gs = self.node.subscribe(keys.GRIPPER_STATE, R.GripperState, queue_size=1, arm=team)
        self._ms = self.node.subscribe(keys.MOTION_STATE, R.MotionState, queue_size=1, arm=team)
        self.stream_pub = self.node.publisher(keys.JOINT_STREAM, R.JointStreamTarget, arm=team)
        self._lock = threading.RLock()
        self._started = threading.Event()
        self._deferred: list[tuple[str, Callable[[], object]]] = []
        self._token: Any = None
        self._listeners: list[Callable[[JointSample], None]] = []
        self._next_callback_ns = 0
        self._pending_state: JointSample | None = None
        self._dispatcher: threading.Thread | None = None
        self._lazy: dict[str, Subscriber[Any]] = {}
        self.phase = "waiting_for_enter"
        self.started_wall: float | None = None
        if started:
            self._take_lease()
            self._started.set()
            self.phase = "running"
        self._js = self.node.subscribe(keys.JOINT_STATE, R.JointState, self._on_joint_state, arm=team)
        # under lockstep a participant's subscribers deliver only at the barrier's releases, and none
        # comes before the start: until then the held world's state (stamped 0) is read directly
        self._preview: list[Any] = []
        self._preview_listeners: list[tuple[str, Callable[[Message], None]]] = []
        self._preview_lock = threading.Lock()   # not _lock: start() holds that while Zenoh's thread delivers
        self._pre_gripper: R.GripperState | None = None
        if self.node.lockstep is not None and not started:
            self._preview = [
                self.node.raw_subscribe(keys.JOINT_STATE.expr(self.node.cell, team), self._preview_joints),
                self.node.raw_subscribe(keys.GRIPPER_STATE.expr(self.node.cell, team), self._preview_gripper)]
        self.node.start_status(self._status)

    # -- state -----------------------------------------------------------------------------------
    def _on_joint_state(self, m: R.JointState) -> None:
        n = len(m.position)
        tau = np.asarray(m.effort_ext, float) if len(m.effort_ext) == n else np.zeros(n)
        s = JointSample(m.header.stamp_ns, np.asarray(m.position, float), np.asarray(m.velocity, float), tau)
        self.history.add(s)
        if self._listeners and s.stamp_ns >= self._next_callback_ns:
            self._next_callback_ns = s.stamp_ns + int(1e9 / STATE_CALLBACK_HZ)
            if self._dispatcher is not None:   # lockstep: on the registered dispatcher thread
                self._pending_state = s
                return
            for cb in list(self._listeners):
                cb(s)

    def add_state_listener(self, cb: Callable[[JointSample], None]) -> None:
        """Call ``cb`` with the joint state at :data:`STATE_CALLBACK_HZ`: on the bus's thread, or
        under lockstep on a registered thread of the barrier (a script callback must not run in the
        barrier agent's delivery, where a wait of it would stop the clock)."""
        with self._lock:
            self._listeners.append(cb)
            if self.node.lockstep is not None and self._dispatcher is None:
                self._dispatcher = self.node.spawn("course-state-callback", self._dispatch_states)

    def _dispatch_states(self) -> None:
        """(lockstep) Hand each due joint state to the listeners, waiting on the bus clock between."""
        from pickbus.course import script_threads   # its waits are the script's: on the bus clock

        script_threads.adopt_thread()
        clock = self.node.clock
        while not clock.closed:
            with clock.cond:
                clock.wait(lambda: self._pending_state is not None, timeout_s=1.0 / STATE_CALLBACK_HZ)
                s, self._pending_state = self._pending_state, None
            if s is not None:
                for cb in list(self._listeners):
                    try:
                        cb(s)
                    except Exception:  # the script's callback: printed, as rospy prints a callback's error
                        traceback.print_exc()

    def _preview_joints(self, data: bytes) -> None:
        """(lockstep, before the start) A joint state of the held world, read past the barrier."""
        m = R.JointState.FromString(data)
        self._on_joint_state(m)
        self._tell_preview(keys.JOINT_STATE.name, m)
        with self.node.clock.cond:
            self.node.clock.cond.notify_all()

    def _preview_gripper(self, data: bytes) -> None:
        self._pre_gripper = g = R.GripperState.FromString(data)
        self._tell_preview(keys.GRIPPER_STATE.name, g)

    def _tell_preview(self, row: str, m: Message) -> None:
        with self._preview_lock:
            listeners = [fn for r, fn in self._preview_listeners if r == row]
        for fn in listeners:
            fn(m)

    def add_preview_listener(self, row: KeySpec, fn: Callable[[Message], None]) -> None:
        """(lockstep, before the start) Also hand ``fn`` the held world's joint or gripper states
        (``row`` :data:`~pickbus.bus.keys.JOINT_STATE` or ``GRIPPER_STATE``; stamped 0) until time
        runs: a ``rospy.Subscriber`` of the joint states sees the arm before ENTER, as in the course.
        Nothing when there is no preview (no lockstep, or started)."""
        with self._preview_lock:
            if self._preview:
                self._preview_listeners.append((row.name, fn))

    def _end_preview(self) -> None:
        """Time runs: the state comes from the barrier's releases only."""
        with self._preview_lock:
            self._preview_listeners = []
        for sub in self._preview:
            try:
                sub.undeclare()
            except Exception:  # a closing session
                pass
        self._preview = []

    def joint_state(self, timeout_s: float = 120.0) -> JointSample:
        """The newest joint state, waiting up to ``timeout_s`` s for the first one (bus s under
        lockstep, wall s otherwise)."""
        s = self.history.latest()
        if s is not None:
            return s
        clock = self.node.clock
        bus, wall = (timeout_s, None) if clock.lockstep else (None, timeout_s)
        with clock.cond:
            clock.wait(lambda: self.history.latest() is not None, timeout_s=bus, wall_timeout_s=wall, on=(self._js.key,))
        s = self.history.latest()
        if s is None:
            raise CourseError(f"no joint state of the {self.team} arm within {timeout_s} s (is the sim running?)")
        return s

    def gripper_state(self) -> R.GripperState | None:
        g = self._gs.latest()
        return g if g is not None else self._pre_gripper

    def motion_state(self) -> R.MotionState | None:
        return self._ms.latest()

    def lazy_subscriber(self, row: KeySpec, cls: type[M]) -> Subscriber[M]:
        """A latest-wins subscriber (queue of one) on ``row`` (no arm), made on the first call and
        kept: what a course call subscribes to only once the script uses it (the middle camera,
        rendered by the sim only while subscribed)."""
        with self._lock:
            sub = self._lazy.get(row.name)
            if sub is None:
                sub = self._lazy[row.name] = self.node.subscribe(row, cls, queue_size=1)
            return typing.cast(Subscriber[M], sub)

    @property
    def motion_key(self) -> str:
        """The motion state's key (a bus-clock wait's wake-up hint)."""
        return self._ms.key

    def _status(self) -> common_pb2.ServiceStatus:
        return self.node.status_message(phase=self.phase)

    # -- the start gate --------------------------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._started.is_set()

    def defer(self, what: str, action: Callable[[], object]) -> bool:
        """Run ``action`` now if the match has started; otherwise keep it for :meth:`start` (in
        order) and say so. True if it ran now."""
        with self._lock:
            if not self.started:
                self._deferred.append((what, action))
                note(f"{what}: the world is held until ENTER; it runs when the match starts")
                return False
        action()
        return True

    def on_start(self, action: Callable[[], object]) -> None:
        """Run ``action`` now if the match has started (bus time is sim time), else quietly once it
        starts, after the deferred actions (:meth:`defer` says so to the script; this does not)."""
        with self._lock:
            if not self.started:
                self._deferred.append(("", action))
                return
        action()

    def start(self, timeout_s: float = 120.0) -> None:
        """ENTER: take the lease (the ``strategy-<team>`` token), wait for sim time to run (at most
        ``timeout_s`` wall s), then run the deferred actions. A second call does nothing."""
        with self._lock:
            if self.started:
                return
            clock = self.node.clock
            if clock.lockstep:
                # the token opens the sim's start barrier; the first release is time 0 (a registered
                # thread's wait has no wall guard: the runner gives up on a sim that never starts)
                self._take_lease()
                with clock.cond:
                    clock.wait(lambda: clock.source == "sim")
                if clock.closed:
                    raise CourseError("the bus closed before sim time started")
                self._end_preview()
            else:
                clock.wait_for_sim(5.0)  # the sim's held clock (paused at 0) comes within ms
                t0 = clock.now_ns()
                self._take_lease()
                with clock.cond:
                    ran = clock.wait(lambda: clock.source != "sim" or clock.now_ns() > t0, wall_timeout_s=timeout_s)
                if not ran:
                    raise CourseError(f"sim time did not start within {timeout_s} s after ENTER")
            self.started_wall = time.monotonic()
            self._started.set()
            self.phase = "running"
            self.node.publish_status_now()
            deferred, self._deferred = self._deferred, []
        for what, action in deferred:
            if what:
                note(f"match started: {what}")
            action()

    def _take_lease(self, timeout_s: float = 30.0) -> None:
        """Declare the ``strategy-<team>`` token (the sim's barrier and the arm's lease renewal), then
        acquire the arm's lease (retried while the bridge has not seen the token yet)."""
        if self._token is None:
            self._token = self.node.session.liveliness().declare_token(
                keys.ALIVE.expr(self.node.cell, service=self.node.service))
        # before sim time runs (no barrier holds anyone yet): the retries are in wall time
        end = time.monotonic() + timeout_s
        while True:
            try:
                self.arm.lease.ensure()
                return
            except LeaseError as exc:
                if time.monotonic() > end:
                    raise CourseError(f"the {self.team} arm's lease was refused: {exc}") from None
                time.sleep(0.1)
            except BusTimeout:
                if time.monotonic() > end:
                    raise CourseError(f"the {self.team} arm's bridge does not answer lease requests") from None

    def close(self) -> None:
        self._end_preview()
        if self.node.lockstep is not None:  # its last marker before the token goes: no rejoin after the drop
            self.node.lockstep.close()
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:  # closing must not raise
                pass
            self._token = None
        self.node.close()


_lock = threading.Lock()
_current: CourseSession | None = None


def session() -> CourseSession:
    """The process's session, made on first use (team from the ``team`` parameter)."""
    global _current
    with _lock:
        if _current is None:
            team = params().get("team")
            if not isinstance(team, str):
                raise CourseError("no 'team' parameter: run the script with `pickbus course run SCRIPT --team blue`")
            _current = CourseSession(team, started=os.environ.get("PICKBUS_COURSE_GATE", "1") == "0")
        return _current


def install(s: CourseSession | None) -> None:
    """Make ``s`` the process's session (tests; None forgets it, without closing it)."""
    global _current
    with _lock:
        _current = s


def current() -> CourseSession | None:
    """The session if one was made."""
    return _current
