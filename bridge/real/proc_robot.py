"""The gateway's robot when the control loop runs in its own process (:mod:`.control_proc`).

:class:`ProcessRobot` is what the bus side (:class:`~bridge.arm_channel.ArmChannel`) sees:
observations from the control process's shared memory (with the hand's state, whose own process the
bus side keeps), readiness from the phases the control process reports, blocking hand commands.
:class:`TrackerProxy` stands in for the channel's tracker: the reference and motion state the
control process's tracker wrote, for the joint-state and motion-state messages.
"""

from __future__ import annotations

import threading

import numpy as np

from bridge.arm_channel import Goal

from bridge.interface import Action, Applied, Observation, RobotInterface, RobotSpec, Vec
from bridge.real.config import GatewayConfig
from bridge.real.control_proc import ControlProcess
from bridge.real.robot import RobotFault, _Hand
from bridge.tracker import TrackerState, TrajectoryTracker
from pickbus.v1 import robot_pb2

__all__ = ["ProcessRobot", "TrackerProxy", "GoalPipe"]


class GoalPipe:
    """The channel's :class:`~bridge.arm_channel.GoalQueue` in process mode (see
    :meth:`~bridge.arm_channel.ArmChannel.delegate_control`): a checked goal appended by the
    intake thread (or a stop by a Zenoh callback) goes to the control process at once, with no relay."""

    def __init__(self, ctl: ControlProcess) -> None:
        self._ctl = ctl
        self._lock = threading.Lock()   # one writer on the pipe at a time

    def append(self, goal: Goal) -> None:
        with self._lock:
            try:
                self._ctl.send("goal", goal)
            except OSError:  # the control process is gone: the gateway reports the fault
                pass

    def popleft(self) -> Goal:
        raise IndexError("goals go straight to the control process")

    def clear(self) -> None:
        """Nothing is queued here."""

    def __len__(self) -> int:
        return 0


class TrackerProxy(TrajectoryTracker):
    """The control process's tracker as the channel reads it: ``pos`` (the reference, rad),
    :meth:`state` (the motion state it last computed, 50 Hz), :attr:`active`."""

    def __init__(self, q0: Vec) -> None:   # no ruckig here: the control process has the real one
        self.pos = np.array(q0, dtype=float)
        self._st = TrackerState(0, robot_pb2.MotionState.IDLE, 1.0, 0.0, self.pos.copy())
        self._is_active = False

    def update(self, ref: Vec, st: TrackerState, active: bool) -> None:
        self.pos = ref
        self._st = st
        self._is_active = active

    def state(self, q_measured: Vec) -> TrackerState:
        return self._st

    @property
    def active(self) -> bool:
        return self._is_active


class ProcessRobot(RobotInterface):
    """One arm whose 1 kHz loop runs in :class:`ControlProcess`; the hand in its own process too."""

    kind = "real"
    gripper_blocks = True

    def __init__(self, cfg: GatewayConfig, spec: RobotSpec, name: str = "blue") -> None:
        self.name = name
        self.cfg = cfg
        self._spec = spec
        self.ctl: ControlProcess | None = None
        self._hand: _Hand | None = None
        self.fault_reason = ""
        self.last_error = ""
        self.connect_s = 0.0
        self.counters: dict[str, int] = {}
        self._obs: Observation | None = None

    @property
    def spec(self) -> RobotSpec:
        return self._spec

    def connect(self) -> None:
        ctl = ControlProcess(self.cfg, self._spec)
        ok, value = ctl.wait_connected()
        if not ok:
            ctl.close()
            raise RobotFault("network", f"cannot connect to {self.cfg.robot_ip}: {value}")
        self.connect_s = float(value)
        try:
            self._hand = _Hand(self.cfg.robot_ip) if self.cfg.gripper else None
        except RobotFault:
            ctl.close()
            raise
        self.ctl = ctl
        self.fault_reason = "control not started yet"   # until the control process reports running

    def disconnect(self) -> None:
        if self.ctl is not None:
            self.ctl.close()
        if self._hand is not None:
            self._hand.close()
        self.ctl = self._hand = None

    @property
    def is_connected(self) -> bool:
        return self.ctl is not None and self.ctl.proc.is_alive()

    @property
    def ready(self) -> bool:
        return self.is_connected and not self.fault_reason

    @property
    def why_not_ready(self) -> str:
        return "not connected" if not self.is_connected else self.fault_reason

    def observe(self) -> Observation:
        """The control process's latest state with the hand's (shared memory: no wait for the robot)."""
        if self.ctl is None:
            raise RobotFault("network", "not connected")
        stamp, q, dq, tau, ref, st, active, mode, counters = self.ctl.state()
        self.counters = counters
        self.ref, self.tracker_state, self.active = ref, st, active
        h = self._hand
        return Observation(
            stamp_ns=stamp, q=q, dq=dq, tau_ext=tau,
            gripper_width=h.width if h else 0.0, gripper_speed=h.speed if h else 0.0,
            gripper_force=h.force if h else 0.0, is_grasped=h.is_grasped if h else False,
            gripper_moving=h.moving if h else False, gripper_command_id=h.command_id if h else 0,
            robot_mode=mode, last_error=self.last_error)

    def send_action(self, action: Action) -> Applied:
        """Not used: the control process writes the references (clipped there)."""
        q = np.clip(np.asarray(action.q_ref, float), self._spec.lower, self._spec.upper)
        return Applied(q_ref=q, clipped=False)

    def send_gripper(self, cmd: robot_pb2.GripperCommand) -> None:
        if self._hand is None:
            raise RobotFault("network", "no gripper configured")
        self._hand.command(cmd)
