"""``core.interfaces.ArmController`` on the bus: the course's arm and gripper API, thread-safe.

Units: rad, rad/s, N m for the arm; m, N for the gripper (a finger's position is half the
opening). Times are bus (sim) seconds. What each call does on pickbus:

- ``safe_move_to_position(q, timeout, threshold, test)``: the course's table check
  (:mod:`pickbus.course.safety`; refused with a printed warning, nothing sent), out-of-range joints
  clamped with the course's warning ("Constraining within range": :func:`clamp_to_limits`, to
  :data:`pickbus.kin.joint_limits.CLAMP_MARGIN_RAD` inside the limits, so the robot accepts the move
  and the moves after it), then one ``joint_trajectory`` whose duration is the course's formula
  (:mod:`pickbus.course.moves`); blocks until the bridge reports the motion arrived, every joint is
  within ``threshold``, ``test()`` returns True (the arm is stopped) or ``timeout`` passed (the
  motion goes on, as in the course).
- ``safe_set_joint_positions_velocities``, ``exec_position_cmd``, ``exec_velocity_cmd``: targets on
  the bridge's streaming command (``joint_stream``: the latest wins; the arm brakes 100 ms after
  the last one, so stream at 10 Hz or more, as a control loop does).
- ``exec_gripper_cmd(pos, force=None)``: through the gripper service, blocking up to
  :data:`GRIPPER_TIMEOUT_S` (bus s under lockstep; off it the wait is in wall s, times
  :data:`GRIPPER_WALL_FACTOR`); a grasp with a force, a move without.

Every blocking wait here is the bus clock's (:meth:`pickbus.bus.clock.BusClock.wait`), so under
lockstep the barrier sees the calling thread waiting, not computing.

Several threads may call at once (e.g. one moving the arm while another runs the gripper): the
arm client is thread-safe and this class keeps its own settings under a lock.
"""

from __future__ import annotations

import itertools
import threading
import time
from typing import Any, Callable, Sequence, Union

import numpy as np


from pickbus.kin.joint_limits import CLAMP_MARGIN_RAD, clamp_positions
from pickbus.bus import keys
from pickbus.bus.compute_cost import charge
from pickbus.client import MotionError
from pickbus.course import UnsupportedCall
from pickbus.course.moves import DEFAULT_SPEED, course_duration, quintic_trajectory
from pickbus.course.safety import Safety, lowest_point
from pickbus.course.session import CourseSession, JointSample, note, session
from pickbus.errors import PickbusError
from pickbus.geometry import FloatArray
from pickbus.kin.panda import PandaModel
from pickbus.v1 import gripper_pb2, robot_pb2 as R

__all__ = ["ArmController", "COURSE_NEUTRAL", "GRIPPER_TIMEOUT_S", "clamp_to_limits", "move_trajectory"]

#: joint values as a course script gives them: a list or an array (rad, rad/s)
Joints = Union[Sequence[float], FloatArray]

#: the course's neutral position (its robot parameters), rad
COURSE_NEUTRAL = (-0.01779206, -0.76012354, 0.01978261, -2.34205014, 0.02984053, 1.54119353, 0.75344866)
#: the longest a gripper command blocks, s (the course's 15 s); the wait is in wall s, so a machine
#: slower than real time gets :data:`GRIPPER_WALL_FACTOR` times as long before it gives up
GRIPPER_TIMEOUT_S = 15.0
GRIPPER_WALL_FACTOR = 4.0
#: how often ``safe_move_to_position``'s ``test()`` is called while the arm moves, bus s
TEST_PERIOD_S = 0.01
#: the course's gripper limits: width clamp (m), force clamp (N), default speed (m/s)
GRIPPER_WIDTH = (0.0001, 0.2)
GRIPPER_FORCE = (0.01, 50.0)
DEFAULT_GRIPPER_SPEED = 0.05
#: the course's grasp band (franka_interface's defaults), m
GRASP_EPSILON = 0.005
#: safe_set_joint_positions_velocities refuses jumps beyond these (norms over the 7 joints)
STREAM_MAX_STEP_RAD = 0.25
STREAM_MAX_DV_RAD_S = 2.0
#: a stream whose last target is older than this (bus s) is over: the next target starts a new one
_STREAM_GAP_S = 0.08
_stream_ids = itertools.count(int(time.time() * 1000) % 1_000_000_000 * 1000 + 500)


def clamp_to_limits(q: Joints, lower: FloatArray, upper: FloatArray,
                    warn: Callable[[str], None] = note) -> FloatArray:
    """``q`` (7 values, rad; more are ignored) as the robot accepts it: each joint beyond its limit
    gets the course's warning ("... Constraining within range.") through ``warn``, and every joint
    is clamped to :data:`~pickbus.kin.joint_limits.CLAMP_MARGIN_RAD` inside the limits (the course
    clamped to the limit itself, which the bridge accepts once but refuses the next move from).
    Raises ValueError unless 7 finite values are given."""
    arr = np.array(list(q)[:7], dtype=np.float64)
    if arr.shape != (7,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"a joint command needs 7 finite values, got {list(q)!r}")
    for j in range(7):
        if not lower[j] <= arr[j] <= upper[j]:
            warn(f"Position {arr[j]:2.2f} for joint {j} violates joint limits "
                 f"[{lower[j]:2.5f},{upper[j]:2.5f}]. Constraining within range.")
    return clamp_positions(lower, upper, arr, CLAMP_MARGIN_RAD)


def move_trajectory(q_now: FloatArray, goal: FloatArray, ratio: float,
                    model: PandaModel) -> R.JointTrajectory:
    """The course move from the reading ``q_now`` to ``goal`` (rad, (7,)) at speed ``ratio``: its
    start is ``q_now`` clamped to the limits (a reading just beyond a limit, the encoders' noise at
    a joint that sits there, must not put the first point outside), so with ``goal`` inside them
    every point is (:func:`pickbus.course.moves.quintic_trajectory`)."""
    q_from = clamp_positions(model.lower, model.upper, q_now, 0.0)
    traj, _ = quintic_trajectory(q_from, goal, course_duration(q_from, goal, ratio, model.vmax), model)
    return traj


class ArmController:
    """The course's ``ArmController`` (``on_state_callback(state)``: called with :meth:`get_state`'s
    dict at 100 Hz of bus time)."""

    def __init__(self, on_state_callback: Callable[[dict[str, Any]], object] | None = None) -> None:
        self._s: CourseSession = session()
        self._lock = threading.RLock()
        m = self._s.model
        self._lower, self._upper, self._vmax = m.lower.copy(), m.upper.copy(), m.vmax.copy()
        self._speed = DEFAULT_SPEED
        self._gripper_speed = DEFAULT_GRIPPER_SPEED
        self._max_width = float(self._s.world.panda.gripper.width_max)
        self._safe = Safety()
        self._stream_id = 0
        self._stream_last_ns = 0
        self._s.joint_state()  # fails clearly when no robot speaks
        self._on_state = on_state_callback
        if on_state_callback is not None:
            self._s.add_state_listener(self._state_changed)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        raise UnsupportedCall(f"ArmController.{name} is not provided by the pickbus course layer "
                              f"(see pickbus/course/arm.py for what is)")

    # -- configuration and parameters ------------------------------------------------------------
    def joint_limits(self) -> list[dict[str, float]]:
        return [{"lower": float(lo), "upper": float(hi)} for lo, hi in zip(self._lower, self._upper)]

    def q_mean(self) -> FloatArray:
        return np.asarray(0.5 * (self._lower + self._upper))

    def n_joints(self) -> int:
        return len(self._lower)

    def n_cmd(self) -> int:
        return len(self._lower)

    def neutral_position(self) -> FloatArray:
        return np.array(COURSE_NEUTRAL)

    def enable_robot(self) -> None:
        """The course re-enables the robot after a reflex; the bridge needs nothing."""

    def set_arm_speed(self, speed: float) -> None:
        """Ratio of the velocity limits for :meth:`safe_move_to_position` (0, 1]."""
        with self._lock:
            self._speed = float(min(1.0, max(1e-3, speed)))

    def set_gripper_speed(self, speed: float) -> None:
        """Finger speed, m/s."""
        with self._lock:
            self._gripper_speed = float(min(0.1, max(1e-3, speed)))

    # -- state -----------------------------------------------------------------------------------
    def _gripper_fingers(self) -> tuple[list[float], list[float]]:
        g = self._s.gripper_state()
        if g is None:
            return [0.0, 0.0], [0.0, 0.0]
        return [g.width / 2.0, g.width / 2.0], [g.force, g.force]

    def get_positions(self, include_gripper: bool = False) -> FloatArray:
        q = list(self._s.joint_state().q)
        return np.array(q + self._gripper_fingers()[0] if include_gripper else q)

    def get_velocities(self, include_gripper: bool = False) -> FloatArray:
        dq = list(self._s.joint_state().dq)
        g = self._s.gripper_state()
        v = [g.speed / 2.0, g.speed / 2.0] if g is not None else [0.0, 0.0]
        return np.array(dq + v if include_gripper else dq)

    def get_torques(self, include_gripper: bool = False) -> FloatArray:
        tau = list(self._s.joint_state().tau)
        return np.array(tau + self._gripper_fingers()[1] if include_gripper else tau)

    def get_gripper_state(self) -> dict[str, FloatArray]:
        """``{'position': [f1, f2], 'force': [g1, g2]}``: each finger's position is half the opening, m."""
        pos, force = self._gripper_fingers()
        return {"position": np.array(pos), "force": np.array(force)}

    def _state_dict(self, s: JointSample) -> dict[str, Any]:
        secs, nsecs = divmod(int(s.stamp_ns), 1_000_000_000)
        return {"position": s.q.copy(), "velocity": s.dq.copy(), "effort": s.tau.copy(),
                "timestamp": {"secs": secs, "nsecs": nsecs}, "gripper_state": self.get_gripper_state()}

    def get_state(self) -> dict[str, Any]:
        return self._state_dict(self._s.joint_state())

    def _state_changed(self, s: JointSample) -> None:
        if self._on_state is not None:
            self._on_state(self._state_dict(s))

    # -- checks ----------------------------------------------------------------------------------
    def _clamped(self, q: Joints) -> FloatArray:
        """``q`` (7 values; more are ignored) inside the joint limits, with the course's warning per
        joint (:func:`clamp_to_limits`)."""
        return clamp_to_limits(q, self._lower, self._upper)

    def _table_safe(self, q: Joints) -> bool:
        if self._safe.test_new_configuration(q):
            return True
        frame, z = lowest_point(q)
        print("Robot will hit the table!!! Aborting the current configuration.", flush=True)
        note(f"refused: {frame} would be at z = {z:.3f} m (the course's limit is {self._safe.margin_m} m); "
             "the arm does not move")
        return False

    # -- blocking moves --------------------------------------------------------------------------
    def safe_move_to_position(self, q: Joints, timeout: float = 10.0, threshold: float = 0.00085,
                              test: Callable[[], bool] | None = None) -> None:
        """Move to ``q`` if the course's table check passes (see the module doc)."""
        if not self._table_safe(q):
            return
        self.move_to_position(q, timeout, threshold, test, is_safe=True)

    def move_to_position(self, joint_angles: Joints, timeout: float = 10.0, threshold: float = 0.00085,
                         test: Callable[[], bool] | None = None, is_safe: bool = False) -> None:
        """The course's unchecked move: raises unless ``is_safe`` (use :meth:`safe_move_to_position`)."""
        if not is_safe:
            raise Exception("!!!++++++++++++++++++++++++++You are not using safe command!!!"
                            "++++++++++++++++++++++++++++++++!!!")
        goal = self._clamped(joint_angles)
        self._s.defer(f"move to {np.round(goal, 3).tolist()}", lambda: self._move(goal, timeout, threshold, test))

    def _move(self, goal: FloatArray, timeout: float, threshold: float, test: Callable[[], bool] | None) -> None:
        for attempt in (1, 2):
            with self._lock:
                ratio = self._speed
            traj = move_trajectory(self._s.joint_state().q, goal, ratio, self._s.model)
            try:
                cid = self._s.arm.execute(traj, wait=False)
                break
            except MotionError as exc:
                if attempt == 1 and exc.code == "NOT_LEASE_HOLDER" and self._lease_again(exc):
                    continue
                note(f"move refused by the robot: {exc}")
                return
            except PickbusError as exc:
                note(f"move not sent: {exc}")
                return
        self._wait_arrival(cid, goal, timeout, threshold, test)

    def _lease_again(self, refused: MotionError) -> bool:
        """A move refused NOT_LEASE_HOLDER: the bridge restarted (a lease from another bridge run) or
        freed the lease (its token went with a router restart). Acquire it again, never a takeover
        (another holder keeps the arm: False); True when the move may be sent again."""
        try:
            self._s.arm.lease.acquire()
        except PickbusError as exc:
            note(f"move refused by the robot: {refused}; the lease was not granted again: {exc}")
            return False
        note(f"move refused ({refused.message}): the arm's lease acquired again, the move sent again")
        return True

    def _wait_arrival(self, cid: int, goal: FloatArray, timeout: float, threshold: float,
                      test: Callable[[], bool] | None) -> bool:
        """Until arrived, within ``threshold`` of ``goal``, preempted by another motion, ``test()``
        (then stop; called every :data:`TEST_PERIOD_S` bus s, outside the wait) or ``timeout`` bus s
        (off lockstep also a wall-time guard against a stalled sim); True if arrived. The wait is
        the bus clock's: under lockstep the barrier sees this thread waiting."""
        clock = self._s.node.clock
        t_end_ns = clock.now_ns() + int(timeout * 1e9)
        wall_end = None if clock.lockstep else time.monotonic() + max(10.0, timeout * 20.0)
        ours_seen = False
        outcome: list[bool] = []

        def over() -> bool:   # holding the clock's condition: no script code here
            nonlocal ours_seen
            ms = self._s.motion_state()
            if ms is not None:
                if ms.command_id == cid:
                    ours_seen = True
                    if ms.phase in (R.MotionState.ARRIVED, R.MotionState.STOPPED):
                        outcome.append(ms.phase == R.MotionState.ARRIVED)
                        return True
                elif ours_seen:  # another command (another thread's) took over
                    outcome.append(False)
                    return True
            js = self._s.history.latest()
            if js is not None and float(np.max(np.abs(js.q - goal))) < threshold:
                outcome.append(True)
                return True
            return False

        while True:
            if test is not None and test():
                self._s.arm.stop()
                return False
            left = (t_end_ns - clock.now_ns()) * 1e-9
            if left <= 0 or clock.closed:
                return False
            step = left if test is None else min(left, TEST_PERIOD_S)
            wall = None if wall_end is None else wall_end - time.monotonic()
            if wall is not None and wall <= 0:
                return False
            with clock.cond:
                if clock.wait(over, timeout_s=step, wall_timeout_s=wall, on=(self._s.motion_key,)):
                    return outcome[-1]

    # -- streamed commands -----------------------------------------------------------------------
    def _stream(self, position: FloatArray | None = None, velocity: FloatArray | None = None) -> None:
        if not self._s.started:
            note("a streamed command before the match started is ignored (the world is held until ENTER)")
            return
        try:
            self._s.arm.lease.ensure()
        except PickbusError as exc:
            note(f"streamed command not sent: {exc}")
            return
        with self._lock:
            now = self._s.node.clock.now_ns()
            if not self._stream_id or now - self._stream_last_ns > _STREAM_GAP_S * 1e9:
                self._stream_id = next(_stream_ids)
            self._stream_last_ns = now
            msg = R.JointStreamTarget(command_id=self._stream_id, lease=self._s.arm.lease.ensure())
            if position is not None:
                msg.position.extend(position.tolist())
            if velocity is not None:
                msg.velocity.extend(velocity.tolist())
            self._s.stream_pub.put(msg)

    def set_joint_positions_velocities(self, positions: Joints, velocities: Joints,
                                       is_safe: bool = False) -> None:
        """The course's unchecked impedance command: raises unless ``is_safe``."""
        if not is_safe:
            raise Exception("!!!++++++++++++++++++++++++++You are not using safe command!!!"
                            "++++++++++++++++++++++++++++++++!!!")
        self._stream(position=self._clamped(positions))

    def safe_set_joint_positions_velocities(self, positions: Joints, velocities: Joints) -> None:
        """Stream ``positions`` unless it is more than 0.25 rad (norm) from the current state, the
        velocities more than 2.0 rad/s from the current ones, or the table check fails (each
        printed, as in the course)."""
        s = self._s.joint_state()
        q = np.asarray(positions, dtype=np.float64)
        dq = np.asarray(velocities, dtype=np.float64)
        if float(np.linalg.norm(q - s.q)) > STREAM_MAX_STEP_RAD:
            print("Next provided pose is too far. Aborting the current configuration", flush=True)
        elif float(np.linalg.norm(dq - s.dq)) > STREAM_MAX_DV_RAD_S:
            print("Next provided velocity is too fast. Aborting the current configruation", flush=True)
        elif self._table_safe(q):
            self.set_joint_positions_velocities(q, dq, is_safe=True)

    def exec_position_cmd(self, cmd: Joints) -> None:
        """Stream a raw position target (an 8th value: the gripper width, commanded first)."""
        values = list(cmd)
        if len(values) > 7:
            self.exec_gripper_cmd(*values[7:])
        self._stream(position=self._clamped(values[:7]))

    def exec_velocity_cmd(self, cmd: Joints) -> None:
        """Stream a joint velocity target, rad/s (the bridge refuses one beyond the limits)."""
        v = np.asarray(list(cmd)[:7], dtype=np.float64)
        if v.shape != (7,) or not np.all(np.isfinite(v)):
            raise ValueError(f"a velocity command needs 7 finite values, got {list(cmd)!r}")
        self._stream(velocity=v)

    # -- gripper ---------------------------------------------------------------------------------
    def exec_gripper_cmd(self, pos: float, force: float | None = None) -> bool:
        """Move the fingers to width ``pos`` (m, clamped to [0.0001, 0.2] and the hand's 0.08); with
        a ``force`` (N, clamped to [0.01, 50]) a grasp. Blocks until done (at most 15 s); True if the
        action finished. Before the match starts it is kept for the start (and returns True)."""
        width = min(self._max_width, min(GRIPPER_WIDTH[1], max(GRIPPER_WIDTH[0], float(pos))))
        with self._lock:
            speed = self._gripper_speed
        G = R.GripperCommand
        if force:
            f = min(GRIPPER_FORCE[1], max(GRIPPER_FORCE[0], float(force)))
            cmd = G(mode=G.GRASP, width=width, speed=speed, force=f, epsilon_inner=GRASP_EPSILON,
                    epsilon_outer=GRASP_EPSILON)
            what = f"grasp at {width:.4f} m with {f:.1f} N"
        else:
            cmd = G(mode=G.MOVE, width=width, speed=speed)
            what = f"gripper to {width:.4f} m"
        done: list[bool] = []
        self._s.defer(what, lambda: done.append(self._gripper(cmd)))
        return done[0] if done else True

    def _gripper(self, cmd: R.GripperCommand) -> bool:
        try:
            charge(self._s.node)   # a decision: its compute cost under lockstep (pickbus.bus.compute_cost)
            cmd.lease = self._s.arm.lease.ensure()   # the arm's lease: the gripper service forwards it
            lockstep = self._s.node.clock.lockstep   # bus s under lockstep, wall s otherwise
            r = self._s.node.query(keys.GRIPPER_ACTION, cmd, gripper_pb2.GripperResult, arm=self._s.team,
                                   timeout_s=GRIPPER_TIMEOUT_S * (1.0 if lockstep else GRIPPER_WALL_FACTOR))
        except PickbusError as exc:
            note(f"gripper command did not finish: {exc}")
            return False
        if r.code != R.REFUSAL_NONE:
            note(f"gripper command refused: {R.RefusalCode.Name(r.code)}: {r.message}")
            return False
        return True

    def open_gripper(self) -> bool:
        """``exec_gripper_cmd(0.198)`` (fully open: the hand's 0.08 m)."""
        return self.exec_gripper_cmd(GRIPPER_WIDTH[1] * (1 - 1e-2))

    def close_gripper(self) -> bool:
        """``exec_gripper_cmd(0.0001)`` (a move: grasping needs a force)."""
        return self.exec_gripper_cmd(GRIPPER_WIDTH[0])
