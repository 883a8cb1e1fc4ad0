"""The bus side of one arm, the same for every bridge (sim or real gateway).

Inputs (``pickbus/<cell>/robot/<arm>/...``): ``joint_target``, ``joint_trajectory``,
``joint_stream``, ``stop``, ``gripper_command``, ``recover``. Outputs: ``joint_state``, ``gripper_state``,
``motion_state``, ``command_result``, ``status``.

Three places, so that neither bus latency nor the size of a command ever reaches the control loop:

- Zenoh callbacks decode and enqueue into a bounded inbox (oldest dropped, counted and answered
  ``PREEMPTED``, so a flood loses no command silently). A ``stop``
  also goes straight to the loop (no wait behind a command being checked) and preempts every
  motion received before it.
- The intake thread checks each command against the robot's limits (refusals: a RefusalCode and
  text; trajectories above :data:`~bridge.limits.MAX_TRAJECTORY_POINTS` are TOO_LARGE),
  prepares trajectories (:func:`~bridge.tracker.prepare_trajectory`), puts the
  ``CommandResult`` on the bus and hands the loop a ready :class:`Goal`.
- :meth:`ArmChannel.control_step`, once per control period, does only the control step: observe,
  take ready goals (cheap), watchdog the stream, check a guarded trajectory's contact
  (:mod:`bridge.guard`), tick the ruckig tracker, send the reference.

Gripper commands of a blocking hand (``RobotInterface.gripper_blocks``, libfranka's Gripper) run
on a gripper worker thread; a non-blocking hand (the sim's) is commanded from the control step.
Nothing outside the limits ever reaches the robot: commands are checked, the reference clipped.
A ``recover`` (``RecoverCommand``) runs :attr:`ArmChannel.recover_handler` (the gateway's phase
machine: libfranka's automatic error recovery), else ``RobotInterface.recover`` (the sim: nothing to
clear), on the intake thread, and is answered on ``command_result`` when it is done.
Streamed targets (``joint_stream``): the latest wins; with none fresh for
:data:`STREAM_TIMEOUT_NS` of the robot's clock the arm brakes (counted ``stream_watchdog``).
"""

from __future__ import annotations

import collections
import logging
import queue
import threading
from typing import Callable, Deque, NamedTuple, Protocol, Union

import numpy as np
import zenoh
from google.protobuf.message import Message

from bridge import limits
from bridge.guard import GuardSpec
from bridge.interface import Action, Observation, RobotInterface, Vec
from bridge.lease import ArmLease
from bridge.tracker import TrajectoryTracker, prepare_trajectory
from pickbus.bus import keys
from pickbus.bus.counters import Counters
from pickbus.bus.node import Node
from pickbus.log import kv
from pickbus.v1 import common_pb2, robot_pb2

__all__ = ["ArmChannel", "Goal", "GoalQueue", "STREAM_TIMEOUT_NS", "GUARD_COUNTERS"]

Command = Union[robot_pb2.JointTarget, robot_pb2.JointTrajectory, robot_pb2.StopCommand, robot_pb2.GripperCommand,
                robot_pb2.JointStreamTarget, robot_pb2.RecoverCommand]
_log = logging.getLogger("pickbus.bridge")
R = robot_pb2
#: A stream brakes when its newest target is older than this on the robot's clock (ns).
STREAM_TIMEOUT_NS = 100_000_000
_MOTION = (R.JointTarget, R.JointTrajectory, R.JointStreamTarget)
#: the counter of a guard's stop, by its cause
GUARD_COUNTERS = {R.MotionState.CONTACT_FORCE: "guard_stop_force", R.MotionState.CONTACT_LAG: "guard_stop_lag"}


class Goal(NamedTuple):
    """A checked command, ready for the control step.

    kind: ``target`` | ``trajectory`` | ``stop`` | ``stream_position`` | ``stream_velocity`` | ``gripper``.
    values: the goal configuration (rad) or stream velocity (rad/s), (7,). points: a prepared trajectory.
    guard: a trajectory's checked contact guard (:mod:`bridge.guard`), or None.
    """

    kind: str
    command_id: int
    values: Vec | None = None
    points: list[tuple[Vec, Vec, float]] | None = None
    scale: float = 1.0
    gripper: robot_pb2.GripperCommand | None = None
    guard: GuardSpec | None = None


class GoalQueue(Protocol):
    """Where checked goals go from the intake thread (a stop: from a Zenoh callback) to whoever runs
    the control step: the channel's own deque, or :meth:`ArmChannel.delegate_control`'s queue."""

    def append(self, goal: Goal) -> None: ...

    def popleft(self) -> Goal: ...

    def clear(self) -> None: ...

    def __len__(self) -> int: ...


class ArmChannel:
    """Bus endpoints + command handling for one arm. Call :meth:`control_step` every control period;
    :meth:`close` stops the intake and gripper threads."""

    def __init__(self, node: Node, robot: RobotInterface, arm: str, inbox_size: int = 16,
                 synchronous: bool = False) -> None:
        self.node = node
        self.robot = robot
        self.arm = arm
        self.spec = robot.spec
        self.counters = Counters()
        self._inbox: Deque[tuple[int, Command]] = collections.deque(maxlen=inbox_size)
        self._wake = threading.Condition()
        self._seq = 0
        self._stop_seq = 0            # motions received before the newest stop are preempted
        self._goals: GoalQueue = collections.deque()   # intake -> control step (deque ops are atomic)
        self._closed = threading.Event()
        self._grip_jobs: queue.Queue[robot_pb2.GripperCommand | None] = queue.Queue()
        self._stream_id = 0           # the command id of the stream the loop follows (0: none)
        self._stream_answered = 0
        self._stream_last_ns = 0
        self.pub_joint = node.publisher(keys.JOINT_STATE, R.JointState, arm=arm)
        self.pub_gripper = node.publisher(keys.GRIPPER_STATE, R.GripperState, arm=arm)
        self.pub_motion = node.publisher(keys.MOTION_STATE, R.MotionState, arm=arm)
        self.pub_result = node.publisher(keys.COMMAND_RESULT, R.CommandResult, arm=arm)
        self.pub_status = node.publisher(keys.ROBOT_STATUS, common_pb2.ServiceStatus, arm=arm)
        obs = robot.observe()
        self.tracker = TrajectoryTracker(self.spec, obs.q)
        self._last_obs: Observation = obs
        self._last_phase = -1
        #: what the last motion and gripper states published said (their on-change publishing)
        self._motion_sent: tuple[int, int] = (-1, -1)
        self._gripper_sent: tuple[int, bool, bool] = (-1, False, False)
        self.frame_id = f"{arm}/panda_link0"
        self._lease_watch: zenoh.Subscriber[None] | None = None
        # the exclusive lease (bridge/lease.py): commands from anyone but its holder are refused
        self.lease = ArmLease(node, arm, self.counters, lambda: self._enqueue(R.StopCommand(command_id=0)))
        #: runs a ``recover`` command (intake thread) and says how it went; None: ``robot.recover()``
        self.recover_handler: Callable[[], limits.Verdict] | None = None
        #: called with every command the intake takes, in order (the sim's command digest)
        self.on_command: Callable[[Message], None] | None = None
        #: called (from the enqueuing thread) when a stop is enqueued: the sim's pacer lets its held
        #: frame go, so nothing stands between the stop and the next control step
        self.on_stop: Callable[[], None] | None = None
        self._holder_gone = ""   #: the lease holder whose token vanished, until it is back
        #: synchronous: no intake thread; the loop's owner calls :meth:`take_commands` (lockstep: a
        #: command is checked at the first step after it arrived, whatever the machine's load)
        self.synchronous = synchronous
        self._threads = ([] if synchronous else
                         [threading.Thread(target=self._intake_loop, name=f"intake-{arm}", daemon=True)])
        if robot.gripper_blocks:
            self._threads.append(threading.Thread(target=self._gripper_loop, name=f"gripper-{arm}", daemon=True))
        for t in self._threads:
            t.start()
        self._subs = [  # a payload above MAX_COMMAND_BYTES is refused TOO_LARGE before it is decoded
            node.subscribe(row, cls, self._enqueue, arm=arm, max_bytes=limits.MAX_COMMAND_BYTES,
                           on_too_large=self._refuser(cls))
            for row, cls in ((keys.JOINT_TARGET, R.JointTarget), (keys.JOINT_TRAJECTORY, R.JointTrajectory),
                             (keys.JOINT_STREAM, R.JointStreamTarget), (keys.STOP, R.StopCommand),
                             (keys.GRIPPER_COMMAND, R.GripperCommand), (keys.RECOVER, R.RecoverCommand))
        ]

    def close(self) -> None:
        """Stop the intake and gripper threads (commands still queued are dropped)."""
        self._closed.set()
        with self._wake:
            self._wake.notify_all()
        self._grip_jobs.put(None)
        for t in self._threads:
            t.join(timeout=5.0)
        self.lease.close()

    # -- lease ---------------------------------------------------------------------------------
    def hold_lease(self, service: str) -> None:
        """Stop the arm smoothly whenever ``service``'s liveliness token vanishes (its lease).

        The controlling service (e.g. ``strategy-blue``) holds the lease simply by being alive; a
        crash or a lost connection removes its token, and the arm brakes instead of finishing a
        motion nobody supervises any more.
        """

        self.lease.reserve(service)   # and only it may acquire the exclusive lease

        def on_change(name: str, alive: bool) -> None:
            if name != service:
                return
            if alive:
                self._holder_gone = ""
                _log.info("lease held", extra=kv(arm=self.arm, holder=service))
            else:
                self._holder_gone = service
                self.counters.inc("lease_lost")
                _log.warning("lease lost: stopping the arm", extra=kv(arm=self.arm, holder=service))
                self._enqueue(R.StopCommand(command_id=0))
            self.node.publish_status_now()   # DEGRADED (or back) at once, not at the next tick

        self._lease_watch = self.node.watch_alive(service, on_change)

    def degraded_reason(self) -> str:
        """Why this arm cannot do its work now ('' when it can): its lease holder (:meth:`hold_lease`)
        was alive and is gone (a crash, a cut link), or its heartbeat stopped (a stalled link:
        :attr:`ArmLease.silent`); the arm holds until it is back."""
        gone, silent = self._holder_gone, self.lease.silent
        if gone:
            return f"arm {self.arm} holds: its lease holder {gone} is gone"
        return f"arm {self.arm} holds: its lease holder {silent} stopped its heartbeat" if silent else ""

    # -- inbox (Zenoh callback threads) ----------------------------------------------------------
    def _refuser(self, cls: type[Message]) -> Callable[[zenoh.ZBytes], None]:
        """Answers an oversized ``cls`` payload TOO_LARGE (its command id read without decoding it)."""

        def refuse(payload: zenoh.ZBytes) -> None:
            size = len(payload)
            self.counters.inc("received")
            self._result(cls(), limits.command_id_of(payload.to_bytes()), limits.Verdict(
                R.TOO_LARGE, f"{cls.DESCRIPTOR.name} of {size / 1e6:.1f} MB refused before decoding: the bridge takes "
                f"at most {limits.MAX_COMMAND_BYTES / 1e6:g} MB (a trajectory of at most "
                f"{limits.MAX_TRAJECTORY_POINTS} points)"))

        return refuse

    def _enqueue(self, msg: Message) -> None:
        dropped: Command | None = None
        with self._wake:
            self._seq += 1
            if isinstance(msg, R.StopCommand):   # straight to the loop: a brake waits for no check
                self._stop_seq = self._seq
                self._goals.append(Goal("stop", msg.command_id))
            if len(self._inbox) == self._inbox.maxlen:
                self.counters.inc("dropped")
                dropped = self._inbox[0][1]
                if isinstance(dropped, R.StopCommand):   # its brake is with the loop already: answered OK
                    self.counters.inc("dropped_stops")
            self._inbox.append((self._seq, msg))  # type: ignore[arg-type]
            self._wake.notify()
        self.counters.inc("received")
        if isinstance(msg, R.StopCommand) and self.on_stop is not None:
            self.on_stop()
        if dropped is not None:  # a flood: the oldest waiting command is answered, never silently lost
            verdict = limits.OK if isinstance(dropped, R.StopCommand) else limits.Verdict(
                R.PREEMPTED, f"dropped unchecked: the inbox of {self._inbox.maxlen} commands was full (newer ones came)")
            self._result(dropped, dropped.command_id, verdict)

    # -- intake thread: checks, results, goals ----------------------------------------------------
    def _intake_loop(self) -> None:
        while not self._closed.is_set():
            with self._wake:
                while not self._inbox and not self._closed.is_set():
                    self._wake.wait(0.5)
                if self._closed.is_set():
                    return
                seq, cmd = self._inbox.popleft()
            self._take(seq, cmd)

    def take_commands(self) -> None:
        """Synchronous mode: check every command received so far (the caller's thread), in order."""
        while True:
            with self._wake:
                if not self._inbox:
                    return
                seq, cmd = self._inbox.popleft()
            self._take(seq, cmd)

    def _take(self, seq: int, cmd: Command) -> None:
        try:
            self._intake(seq, cmd)
        except Exception:  # a bug in a check must not end the intake: refuse and go on
            _log.exception("intake failed", extra=kv(arm=self.arm, type=cmd.DESCRIPTOR.name))
            self.counters.inc("intake_error")

    def _intake(self, seq: int, cmd: Command) -> None:
        if self.on_command is not None:
            self.on_command(cmd)
        if isinstance(cmd, _MOTION) and seq < self._stop_seq:
            self._result(cmd, cmd.command_id, limits.Verdict(R.PREEMPTED, "a stop received after it came first"))
            return
        held = self.lease.check(cmd)   # NOT_LEASE_HOLDER unless sent under the lease (a stop always passes)
        if not held.ok:
            self._result(cmd, cmd.command_id, held)
            return
        if isinstance(cmd, R.RecoverCommand):   # for a robot that is not ready: no NOT_READY check
            self._result(cmd, cmd.command_id, self._recover())
            return
        if not isinstance(cmd, R.StopCommand) and not self.robot.ready:
            self._result(cmd, cmd.command_id, limits.Verdict(R.NOT_READY, f"robot not ready: {self.robot.why_not_ready}"))
            return
        if isinstance(cmd, R.JointTarget):
            v, q = limits.check_target(self.spec, cmd)
            if v.ok:
                self._goals.append(Goal("target", cmd.command_id, values=q, scale=cmd.velocity_scale or 1.0))
            self._result(cmd, cmd.command_id, v)
        elif isinstance(cmd, R.JointTrajectory):
            q_now = self._last_obs.q
            v, pts = limits.check_trajectory(self.spec, cmd, q_now)
            guard: GuardSpec | None = None
            if v.ok:
                v, guard = limits.check_guard(self.spec, cmd)
                if v.message.startswith(limits.GUARD_FORCE_UNAVAILABLE):
                    self.counters.inc(limits.GUARD_FORCE_UNAVAILABLE)
            if v.ok:
                self._goals.append(Goal("trajectory", cmd.command_id, points=prepare_trajectory(self.spec, pts, q_now),
                                        guard=guard))
            self._result(cmd, cmd.command_id, v)
        elif isinstance(cmd, R.JointStreamTarget):
            v, vals, is_vel = limits.check_stream(self.spec, cmd)
            if v.ok:
                self._goals.append(Goal("stream_velocity" if is_vel else "stream_position", cmd.command_id,
                                        values=vals))
                self.counters.inc("stream_targets")
            if not v.ok or cmd.command_id != self._stream_answered:  # a stream's first target, and refusals
                self._stream_answered = cmd.command_id if v.ok else self._stream_answered
                self._result(cmd, cmd.command_id, v)
        elif isinstance(cmd, R.StopCommand):
            self._result(cmd, cmd.command_id, limits.OK)   # its goal is already with the loop
        elif isinstance(cmd, R.GripperCommand):
            v = limits.check_gripper(self.spec, cmd)
            if v.ok:
                if self.robot.gripper_blocks:
                    self._grip_jobs.put(cmd)
                else:
                    self._goals.append(Goal("gripper", cmd.command_id, gripper=cmd))
            self._result(cmd, cmd.command_id, v)

    def _recover(self) -> limits.Verdict:
        """Clear the robot's error (intake thread): the handler's verdict, else ``robot.recover()``'s."""
        self.counters.inc("recover_requests")
        if self.recover_handler is not None:
            return self.recover_handler()
        try:
            self.robot.recover()
        except Exception as e:  # the robot's own failure to recover: a refusal with its reason
            return limits.Verdict(R.NOT_READY, f"recovery failed: {e}")
        return limits.OK

    def _gripper_loop(self) -> None:
        while True:
            cmd = self._grip_jobs.get()
            if cmd is None or self._closed.is_set():
                return
            try:
                self.robot.send_gripper(cmd)
            except Exception as e:  # the hand's own failure (e.g. a lost connection): reported, not fatal
                self.counters.inc("gripper_error")
                _log.warning("gripper command failed", extra=kv(arm=self.arm, command_id=cmd.command_id,
                                                                 error=str(e)))

    def _result(self, cmd: Message, command_id: int, verdict: limits.Verdict) -> None:
        self.counters.inc("accepted" if verdict.ok else "refused")
        if not verdict.ok:
            name = R.RefusalCode.Name(verdict.code)
            self.counters.inc(f"refused_{name.lower()}")
            self.node.ratelog.warning(f"refuse:{self.arm}:{name}", "command refused", arm=self.arm,
                                      type=cmd.DESCRIPTOR.name, code=name, reason=verdict.message)
        self.pub_result.put(R.CommandResult(command_id=command_id, accepted=verdict.ok, code=verdict.code,
                                            message=verdict.message, command_type=cmd.DESCRIPTOR.full_name))

    # -- control loop --------------------------------------------------------------------------
    def control_step(self) -> Observation:
        """Observe, take ready goals, watchdog the stream, advance the reference, send it."""
        obs = self.robot.observe()
        self._last_obs = obs
        while self._goals:
            self._apply(self._goals.popleft(), obs)
        if self._stream_id and obs.stamp_ns - self._stream_last_ns > STREAM_TIMEOUT_NS:
            self.tracker.stop(self._stream_id)
            self._stream_id = 0
            self.counters.inc("stream_watchdog")
        trip = self.tracker.check_contact(obs.stamp_ns, obs.q, obs.tau_ext)
        if trip is not None:
            self.counters.inc(GUARD_COUNTERS[trip.cause])
        q_ref = self.tracker.tick()
        applied = self.robot.send_action(Action(q_ref=q_ref))
        if applied.clipped:
            self.counters.inc("reference_clipped")
        return obs

    def observe_only(self) -> Observation:
        """Read the state without controlling (idle or in a fault): the reference holds where the arm is."""
        obs = self.robot.observe()
        self._last_obs = obs
        self._goals.clear()
        self._stream_id = 0
        self.tracker.hold(obs.q)
        return obs

    @property
    def last_observation(self) -> Observation:
        return self._last_obs

    def delegate_control(self, tracker: TrajectoryTracker, goals: GoalQueue) -> None:
        """Someone else runs the control step (the real gateway's control process): the channel keeps
        its bus endpoints, checks, lease and answers; each checked goal goes to ``goals`` the moment it
        is accepted, and ``tracker`` gives the reference and motion state the channel publishes. Then
        :meth:`mirror` replaces :meth:`control_step`. Call before the first command arrives."""
        self.tracker = tracker
        self._goals = goals

    def mirror(self, obs: Observation) -> None:
        """The latest observation, from whoever runs the control step (see :meth:`delegate_control`)."""
        self._last_obs = obs

    def _apply(self, g: Goal, obs: Observation) -> None:
        stream = g.kind.startswith("stream")
        if g.kind != "gripper":  # any motion goal ends a running stream; a gripper command leaves it
            self._stream_id = g.command_id if stream else 0
        if g.kind == "target" and g.values is not None:
            self.tracker.set_target(g.values, g.command_id, g.scale)
        elif g.kind == "trajectory" and g.points is not None:
            self.tracker.start_prepared(g.points, g.command_id, g.guard)
        elif g.kind == "stop":
            self.tracker.stop(g.command_id)
        elif g.kind == "stream_position" and g.values is not None:
            self.tracker.stream_position(g.values, g.command_id)
        elif g.kind == "stream_velocity" and g.values is not None:
            self.tracker.stream_velocity(g.values, g.command_id)
        elif g.kind == "gripper" and g.gripper is not None:
            self.robot.send_gripper(g.gripper)
        if stream:
            self._stream_last_ns = obs.stamp_ns

    # -- publishing ----------------------------------------------------------------------------
    def publish_joint_state(self, stamp_ns: int) -> None:
        o = self._last_obs
        msg = R.JointState(name=self.spec.joint_names, position=o.q.tolist(), velocity=o.dq.tolist(),
                           effort_ext=o.tau_ext.tolist() if self.spec.external_torque else [],
                           position_cmd=self.tracker.pos.tolist())
        msg.header.stamp_ns = stamp_ns
        self.pub_joint.put(msg, frame_id=self.frame_id)

    def publish_gripper_state(self, stamp_ns: int, *, on_change: bool = False) -> None:
        """Publish the gripper state; ``on_change``: only if its command, motion or grasp changed
        since the last one published (the sim under lockstep: a change at once, the rest slower)."""
        o = self._last_obs
        now = (o.gripper_command_id, o.gripper_moving, o.is_grasped)
        changed = now != self._gripper_sent
        if on_change and not changed:
            return
        self._gripper_sent = now
        msg = R.GripperState(width=o.gripper_width, max_width=self.spec.gripper_max_width, speed=o.gripper_speed,
                             force=o.gripper_force, is_grasped=o.is_grasped, is_moving=o.gripper_moving,
                             command_id=o.gripper_command_id)
        msg.header.stamp_ns = stamp_ns
        self.pub_gripper.put(msg, frame_id=f"{self.arm}/hand", wake=changed)  # periodic: no barrier step

    def publish_motion_state(self, stamp_ns: int, *, on_change: bool = False) -> None:
        """Publish the motion state; ``on_change``: only if its command or phase changed since the
        last one published (the sim under lockstep: an arrival at once, the progress slower)."""
        if on_change and self.tracker.phase_now(self._last_obs.q) == self._motion_sent:
            return
        st = self.tracker.state(self._last_obs.q)
        changed = (st.command_id, st.phase) != self._motion_sent
        self._motion_sent = (st.command_id, st.phase)
        msg = R.MotionState(command_id=st.command_id, phase=st.phase, progress=st.progress,
                            time_remaining_s=st.time_remaining_s,
                            max_joint_error=float(np.max(np.abs(self._last_obs.q - st.goal))),
                            stop_cause=st.stop_cause, contact_force_z_n=st.contact_force_z_n,
                            contact_lag_m=st.contact_lag_m, contact_stamp_ns=st.contact_stamp_ns)
        msg.header.stamp_ns = stamp_ns
        self.pub_motion.put(msg, wake=changed)   # the progress alone calls for no barrier step
        if st.phase != self._last_phase:
            _log.info("motion phase", extra=kv(arm=self.arm, command_id=st.command_id,
                                               phase=R.MotionState.Phase.Name(st.phase)))
            self._last_phase = st.phase

    def status_message(self, phase: str, fault: str = "") -> common_pb2.ServiceStatus:
        """This arm's status: FAULT with ``fault`` as its reason when given, the bridge kind, counters."""
        S = common_pb2.ServiceStatus
        msg = self.node.status_message(state=S.FAULT if fault else S.RUNNING, phase=phase,
                                       last_error=fault or self._last_obs.last_error,
                                       extra=self.counters.snapshot().items())
        msg.service = f"robot/{self.arm}"
        msg.state_reason = fault
        msg.bridge_kind = self.robot.kind
        return msg

    def publish_status(self, phase: str, fault: str = "") -> None:
        self.pub_status.put(self.status_message(phase, fault))
        self.lease.publish()   # lease_state at the status rate (and on every change)
