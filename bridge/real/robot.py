"""FrankaRobot: one Panda or FR3 with its hand through pylibfranka, behind :class:`RobotInterface`.

The control loop (:meth:`observe` then :meth:`send_action`, once a millisecond) is libfranka's
active joint-position control: ``readOnce`` blocks until the robot's next state, ``writeOnce``
sends the reference. Before control starts and after a fault, :meth:`observe` reads the state once
(``read_once``). A reflex or lost connection raises out of :meth:`observe` / :meth:`send_action` as
a :class:`RobotFault`; the gateway reports it and may :meth:`recover`.

Stamps are the bus clock (wall time on a real cell) at the moment the state was read, so a camera
stamping on the same clock can be matched to joint states. The hand runs in its own process (pylibfranka
holds the GIL while a grasp blocks). Its speed, motion and command id,
which libfranka does not report, are derived here as the sim's hand does: speed from successive
widths, moving while a command runs, the id of the last command taken.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import threading
import time
from multiprocessing.connection import Connection
from typing import Any, Iterator

import numpy as np

from bridge.interface import Action, Applied, Observation, RobotInterface, RobotSpec
from bridge.real.config import GatewayConfig
from pickbus.errors import PickbusError
from pickbus.v1 import robot_pb2

__all__ = ["FrankaRobot", "RobotFault"]

G = robot_pb2.GripperCommand


class RobotFault(PickbusError, RuntimeError):
    """The robot stopped taking commands: a reflex (``reflex``) or a lost connection (``network``)."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind


def _mode_name(mode: Any) -> str:
    return str(getattr(mode, "name", mode)).split(".")[-1]


def _hand_process(ip: str, conn: Connection, shared: Any) -> None:
    """The hand's own process: pylibfranka holds the GIL in its blocking calls, so a grasp that
    blocks for seconds must not share an interpreter with the control loop. ``shared`` holds
    (width m, grasped 0/1, speed m/s, alive 0/1); commands come and answers go over ``conn``."""
    import pylibfranka as pf

    try:
        g = pf.Gripper(ip)
        st = g.read_once()
    except Exception as e:
        conn.send(("error", str(e)))
        return
    shared[0], shared[1], shared[3] = float(st.width), float(st.is_grasped), 1.0
    conn.send(("ready", float(st.max_width)))
    stop = threading.Event()

    def read_loop() -> None:
        prev_w, prev_t = shared[0], time.monotonic()
        while not stop.is_set():
            try:
                st = g.read_once()
            except Exception:  # the hand went away
                shared[3] = 0.0
                stop.wait(0.1)
                continue
            now, w = time.monotonic(), float(st.width)
            if now - prev_t >= 0.02:
                shared[2] = (w - prev_w) / (now - prev_t)
                prev_w, prev_t = w, now
            shared[0], shared[1], shared[3] = w, float(st.is_grasped), 1.0
            stop.wait(0.005)

    threading.Thread(target=read_loop, daemon=True).start()
    while True:
        try:
            job = conn.recv()
        except EOFError:
            break
        if job is None:
            break
        mode, width, speed, force, eps_in, eps_out = job
        try:
            if mode == G.MOVE:
                ok = g.move(width, speed)
            elif mode == G.GRASP:
                ok = g.grasp(width, speed, force, eps_in, eps_out)
            elif mode == G.HOMING:
                ok = g.homing()
            else:
                ok = g.stop()
            st = g.read_once()
            shared[0], shared[1], shared[2] = float(st.width), float(st.is_grasped), 0.0
            conn.send(("done", bool(ok)))
        except Exception as e:
            conn.send(("error", str(e)))
    stop.set()


class _Hand:
    """The Franka Hand, driven by :func:`_hand_process`; :meth:`command` blocks (gripper worker)."""

    def __init__(self, ip: str) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._shared = ctx.RawArray("d", 4)
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_hand_process, args=(ip, child, self._shared), name="franka-hand",
                                 daemon=True)
        self._proc.start()
        if not self._conn.poll(30.0):
            self.close()
            raise RobotFault("network", f"gripper at {ip}: no answer")
        kind, value = self._conn.recv()
        if kind != "ready":
            self.close()
            raise RobotFault("network", f"gripper at {ip}: {value}")
        self.max_width = float(value)
        self.moving = False
        self.force = 0.0
        self.command_id = 0
        self.error = ""

    @property
    def width(self) -> float:
        return float(self._shared[0])

    @property
    def is_grasped(self) -> bool:
        return bool(self._shared[1] > 0.5)

    @property
    def speed(self) -> float:
        return 0.0 if not self.moving else float(self._shared[2])

    def command(self, cmd: robot_pb2.GripperCommand) -> None:
        """Run one hand command to its end in the hand's process (blocks: call from the gripper worker)."""
        self.command_id = cmd.command_id
        self.moving = True
        self.force = cmd.force if cmd.mode == G.GRASP else 0.0
        try:
            self._conn.send((cmd.mode, cmd.width, cmd.speed, cmd.force, cmd.epsilon_inner, cmd.epsilon_outer))
            kind, value = self._conn.recv()
            if kind == "error":
                self.error = f"gripper: {value}"
                raise RobotFault("network", self.error)
        except (EOFError, OSError) as e:
            self.error = f"gripper process gone: {e}"
            raise RobotFault("network", self.error) from e
        finally:
            self.moving = False

    def close(self) -> None:
        try:
            self._conn.send(None)
        except OSError:  # the process is already gone
            pass
        self._proc.join(timeout=3.0)
        if self._proc.is_alive():
            self._proc.terminate()
            self._proc.join(timeout=3.0)


class FrankaRobot(RobotInterface):
    """One arm through libfranka (``pylibfranka``): real Panda / FR3, or franky-sim for tests."""

    kind = "real"
    gripper_blocks = True

    def __init__(self, cfg: GatewayConfig, spec: RobotSpec, name: str = "blue") -> None:
        self.name = name
        self.cfg = cfg
        self._spec = spec
        self._robot: Any = None
        self._ctl: Any = None
        self._hand: _Hand | None = None
        self._fault = ""
        self.last_error = ""
        self.last_period_s = 0.0     # the robot's period between the last two states (missed cycles)
        self._mode = "unknown"
        self.q_d = np.zeros(7)       # the robot's last desired joint positions (rad): where control restarts

    @property
    def spec(self) -> RobotSpec:
        return self._spec

    # -- connection ----------------------------------------------------------------------------
    def connect(self) -> None:
        import pylibfranka as pf

        rt = pf.RealtimeConfig.kIgnore if self.cfg.realtime_ignore else pf.RealtimeConfig.kEnforce
        try:
            self._robot = pf.Robot(self.cfg.robot_ip, rt)
            self._hand = _Hand(self.cfg.robot_ip) if self.cfg.gripper else None
        except Exception as e:
            self._robot = None
            raise RobotFault("network", f"cannot connect to {self.cfg.robot_ip}: {e}") from e
        self._fault = ""

    def disconnect(self) -> None:
        self.stop_control()
        if self._hand is not None:
            self._hand.close()
        self._hand = None
        self._robot = None

    @property
    def is_connected(self) -> bool:
        return self._robot is not None

    @property
    def ready(self) -> bool:
        return self._robot is not None and not self._fault

    @property
    def why_not_ready(self) -> str:
        if self._robot is None:
            return "not connected"
        return self._fault

    def fault(self, message: str) -> None:
        """Mark the robot as not ready (the gateway saw a fault)."""
        self._fault = message or "fault"
        self.last_error = self._fault

    # -- control -------------------------------------------------------------------------------
    def start_control(self) -> None:
        """Start libfranka's joint-position control (the loop then runs observe/send_action at 1 kHz)."""
        import pylibfranka as pf

        mode = pf.ControllerMode.JointImpedance if self.cfg.control_mode == "joint_impedance" \
            else pf.ControllerMode.CartesianImpedance
        self._ctl = self._robot.start_joint_position_control(mode)

    def stop_control(self) -> None:
        if self._ctl is not None and self._robot is not None:
            try:
                self._robot.stop()
            except Exception:  # stopping a control that already failed: nothing left to stop
                pass
        self._ctl = None

    def recover(self) -> None:
        """libfranka's automatic error recovery; clears the fault when it succeeds."""
        if self._robot is None:
            raise RobotFault("network", "not connected")
        self.stop_control()
        with self._faults():
            self._robot.automatic_error_recovery()
        self._fault = ""

    @property
    def in_control(self) -> bool:
        return self._ctl is not None

    def _read(self) -> Any:
        with self._faults():
            if self._ctl is not None:
                state, period = self._ctl.readOnce()
                self.last_period_s = float(period.to_sec())
                return state
            return self._robot.read_once()

    @contextlib.contextmanager
    def _faults(self) -> Iterator[None]:
        """libfranka's exceptions as :class:`RobotFault` (``network`` or ``reflex``); either ends
        the active control."""
        import pylibfranka as pf

        try:
            yield
        except pf.NetworkException as e:
            self._ctl = None
            raise RobotFault("network", str(e)) from e
        except (pf.ControlException, pf.CommandException, pf.InvalidOperationException) as e:
            self._ctl = None
            raise RobotFault("reflex", str(e)) from e

    def observe(self) -> Observation:
        if self._robot is None:
            raise RobotFault("network", "not connected")
        st = self._read()
        stamp = time.time_ns()
        self.q_d = np.asarray(st.q_d, float)
        self._mode = _mode_name(st.robot_mode)
        errors = str(st.last_motion_errors) if st.last_motion_errors else ""
        if errors:
            self.last_error = errors
        h = self._hand
        return Observation(
            stamp_ns=stamp, q=np.asarray(st.q, float), dq=np.asarray(st.dq, float),
            tau_ext=np.asarray(st.tau_ext_hat_filtered, float),
            gripper_width=h.width if h else 0.0, gripper_speed=h.speed if h else 0.0,
            gripper_force=h.force if h else 0.0, is_grasped=h.is_grasped if h else False,
            gripper_moving=h.moving if h else False, gripper_command_id=h.command_id if h else 0,
            robot_mode=self._mode, last_error=self.last_error,
        )

    def send_action(self, action: Action) -> Applied:
        import pylibfranka as pf

        q = np.asarray(action.q_ref, float)
        safe = np.clip(q, self._spec.lower, self._spec.upper)
        clipped = bool(np.any(safe != q))
        if self._ctl is None:
            return Applied(q_ref=safe, clipped=clipped)
        with self._faults():
            self._ctl.writeOnce(pf.JointPositions(safe.tolist()))
        return Applied(q_ref=safe, clipped=clipped)

    def send_gripper(self, cmd: robot_pb2.GripperCommand) -> None:
        if self._hand is None:
            raise RobotFault("network", "no gripper configured")
        self._hand.command(cmd)
