"""The hardware interface every robot bridge implements (sim today, a libfranka gateway later).

In the spirit of LeRobot's Robot class: specs are readable before ``connect``; ``send_action``
returns what was really applied (after clipping to limits), so the bus side can report it.
All joint quantities are (7,) float64 arrays in the robot's base frame conventions; widths in m.
"""

from __future__ import annotations

import abc
import dataclasses
from typing import NamedTuple

import numpy as np
import numpy.typing as npt

from pickbus.geometry import FloatArray as Vec
from pickbus.kin.panda import PandaModel
from pickbus.v1 import robot_pb2

__all__ = ["Vec", "RobotSpec", "Observation", "Action", "Applied", "RobotInterface", "InProcessRobot", "Frame",
           "CameraInterface"]


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """Limits and names of the arm (rad, rad/s, rad/s^2, rad/s^3; gripper width in m)."""

    joint_names: tuple[str, ...]
    lower: Vec
    upper: Vec
    max_velocity: Vec
    max_acceleration: Vec
    max_jerk: Vec
    gripper_max_width: float
    gripper_max_force: float
    control_period_s: float
    #: the arm's kinematics (TCP force and height for contact guards); None: guarded moves refused
    kinematics: PandaModel | None = None
    #: whether ``Observation.tau_ext`` estimates the external torques (False: unknown, not published,
    #: and a contact guard's force check is dropped)
    external_torque: bool = True


class Observation(NamedTuple):
    """One reading of the arm. ``stamp_ns`` on the robot's clock (sim time for the sim)."""

    stamp_ns: int
    q: Vec            # rad (7,)
    dq: Vec           # rad/s (7,)
    tau_ext: Vec      # N m (7,), zeros where unknown
    gripper_width: float     # m
    gripper_speed: float     # m/s
    gripper_force: float     # N (commanded grasp force)
    is_grasped: bool
    gripper_moving: bool
    gripper_command_id: int
    robot_mode: str = "idle"  # libfranka's RobotMode name (kIdle, kMove, kReflex, ...); "sim" for the sim
    last_error: str = ""      # the last reflex/error the robot reported ("" = none)


class Action(NamedTuple):
    """A joint position reference for this control period (rad, (7,))."""

    q_ref: Vec


class Applied(NamedTuple):
    """What the robot really applied: the (clipped) reference and whether clipping happened."""

    q_ref: Vec
    clipped: bool


class RobotInterface(abc.ABC):
    """One arm with its hand. Implementations: :class:`bridge.sim.robot.SimRobot`,
    :class:`bridge.real.robot.FrankaRobot` (libfranka)."""

    name: str
    #: ``sim`` or ``real`` (reported as the bridge kind)
    kind: str = "sim"
    #: whether :meth:`send_gripper` blocks until the fingers stop (then it runs on a worker thread)
    gripper_blocks: bool = False

    @property
    def ready(self) -> bool:
        """Whether motion commands can be taken now (connected and not in a fault)."""
        return self.is_connected

    @property
    def why_not_ready(self) -> str:
        """Human text for :attr:`ready` being False."""
        return "" if self.ready else "not connected"

    def recover(self) -> None:
        """Clear a reflex/error so the robot moves again (libfranka's automatic error recovery)."""

    @property
    @abc.abstractmethod
    def spec(self) -> RobotSpec:
        """Limits and names, available before :meth:`connect`."""

    @abc.abstractmethod
    def connect(self) -> None: ...

    @abc.abstractmethod
    def disconnect(self) -> None: ...

    @property
    @abc.abstractmethod
    def is_connected(self) -> bool: ...

    @abc.abstractmethod
    def observe(self) -> Observation: ...

    @abc.abstractmethod
    def send_action(self, action: Action) -> Applied:
        """Apply a joint position reference; never outside the position limits."""

    @abc.abstractmethod
    def send_gripper(self, cmd: robot_pb2.GripperCommand) -> None:
        """Start a Franka Hand operation (move, grasp, stop, homing); validated by the caller."""


class InProcessRobot(RobotInterface):
    """A robot with no connection to make (an in-process sim arm, a kinematic test arm): its spec is
    ``self._spec`` (set by the subclass), ``connect``/``disconnect`` only flip ``is_connected``."""

    _spec: RobotSpec
    _connected: bool = False

    @property
    def spec(self) -> RobotSpec:
        return self._spec

    def connect(self) -> None:
        self._connected = True

    def disconnect(self) -> None:
        self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected


class Frame(NamedTuple):
    stamp_ns: int
    rgb: npt.NDArray[np.uint8]   # (H, W, 3)


class CameraInterface(abc.ABC):
    """A camera with freshness-checked reads."""

    @abc.abstractmethod
    def read_latest(self, max_age_s: float) -> Frame | None:
        """The newest frame if it is at most ``max_age_s`` old (robot clock), else None."""
