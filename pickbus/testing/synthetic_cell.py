"""A synthetic cell for ``pickbus bench scale``: full-rate sensor traffic of one cell from one light
process, with the real bridge command path and no physics.

:class:`KinematicRobot` is a :class:`~bridge.interface.RobotInterface` whose joints are
exactly where the reference puts them (perfect tracking: ``q`` is the last reference sent, ``dq``
its difference over the control period; the hand goes to a commanded width at once). It is not a
sim: no dynamics, no contacts, no gravity.

:class:`SyntheticCell` runs both arms behind the REAL :class:`~bridge.arm_channel.ArmChannel`
(inbox, intake thread, limits checks, lease check, ``command_result`` on the bus, the ruckig
tracker) driven by the kinematic robots, in one cell ``pickbus/<cell>/...``:

- every control period (2 ms, 500 Hz wall clock): each arm's ``control_step`` and ``joint_state``;
- 50 Hz: ``gripper_state`` and ``motion_state``; 1 Hz: the arms' ``status`` (with the lease state);
- ``--camera-hz`` (30 Hz): both arms' 800x448 RGB8 ``camera/image`` (frames from
  :func:`pickbus.testing.traffic.make_frames`, the messages built once per frame and arm, only the
  header changes per put), on a thread of its own so a 1 MB image never delays a control step.

Time: the cell's stamps are its own control-step time (``step * 2 ms`` from the start, ns), set
on the node's clock like the sim does. A step that is late by more than
:data:`MAX_LAG_STEPS` periods (a starved process) is not caught up in a burst: the schedule
restarts from now and the skipped steps are counted (``steps_skipped``), as a robot's real-time
loop would miss them. Production code never imports this module (tests and benches only).

As a process (the robot host of a link rig): ``python -m pickbus.testing.synthetic_cell --router
ENDPOINT --cell CELL [--camera-hz HZ] [--jpeg-quality Q]``, both arms until SIGTERM, its node
called ``bridge-<cell>``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

import numpy as np

from bridge.arm_channel import ArmChannel
from bridge.interface import Action, Applied, InProcessRobot, Observation, RobotSpec, Vec
from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.testing.traffic import H, W, make_frames
from pickbus.image_codec import jpeg_bytes
from pickbus.v1 import camera_pb2, robot_pb2
from pickbus.world.config import WorldConfig, load_world
from pickbus.kin.panda import PandaModel

__all__ = ["KinematicRobot", "SyntheticCell", "CONTROL_PERIOD_S", "MAX_LAG_STEPS", "kinematic_spec", "main",
           "process_argv"]

#: control period of the synthetic cell, s (the sim's physics step: joint state at 500 Hz)
CONTROL_PERIOD_S = 0.002
#: a loop later than this many periods restarts its schedule instead of bursting to catch up
MAX_LAG_STEPS = 10
JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))


def kinematic_spec(world: WorldConfig, control_period_s: float = CONTROL_PERIOD_S) -> RobotSpec:
    """The Panda's limits from the world config (the same numbers the sim bridge uses)."""
    p = world.panda
    return RobotSpec(joint_names=JOINT_NAMES, lower=np.asarray(p.joint_lower, float),
                     upper=np.asarray(p.joint_upper, float), max_velocity=np.asarray(p.velocity_limit, float),
                     max_acceleration=np.asarray(p.acceleration_limit, float),
                     max_jerk=np.asarray(p.jerk_limit, float), gripper_max_width=p.gripper.width_max,
                     gripper_max_force=p.gripper.max_force, control_period_s=control_period_s,
                     kinematics=PandaModel.from_world(world))


class KinematicRobot(InProcessRobot):
    """One arm that is where its reference is (no physics). ``stamp_ns`` is set by the owner's loop
    (:meth:`set_time`); joint values in rad, rad/s; widths in m."""

    def __init__(self, name: str, spec: RobotSpec, q0: Vec) -> None:
        self.name = name
        self.kind = "sim"
        self._spec = spec
        self._q = np.clip(np.asarray(q0, float), spec.lower, spec.upper)
        self._dq = np.zeros_like(self._q)
        self._zeros = np.zeros_like(self._q)
        self._width = spec.gripper_max_width
        self._force = 0.0
        self._grip_id = 0
        self._stamp_ns = 0

    def set_time(self, stamp_ns: int) -> None:
        """The robot clock of the next observation (ns)."""
        self._stamp_ns = stamp_ns

    def observe(self) -> Observation:
        return Observation(stamp_ns=self._stamp_ns, q=self._q, dq=self._dq, tau_ext=self._zeros,
                           gripper_width=self._width, gripper_speed=0.0, gripper_force=self._force,
                           is_grasped=False, gripper_moving=False, gripper_command_id=self._grip_id,
                           robot_mode="sim")

    def send_action(self, action: Action) -> Applied:
        q = np.asarray(action.q_ref, float)
        safe = np.clip(q, self._spec.lower, self._spec.upper)
        self._dq = (safe - self._q) / self._spec.control_period_s
        self._q = safe
        return Applied(q_ref=safe, clipped=bool(np.any(safe != q)))

    def send_gripper(self, cmd: robot_pb2.GripperCommand) -> None:
        self._grip_id = cmd.command_id
        if cmd.width > 0.0:
            self._width = min(float(cmd.width), self._spec.gripper_max_width)
        self._force = float(cmd.force)


class SyntheticCell:
    """Both arms of one cell on ``node``: real arm channels, kinematic robots, cameras. :meth:`run`
    until :attr:`stop` is set; :attr:`steps` and :attr:`images` count what was published."""

    def __init__(self, node: Node, arms: tuple[str, ...] = ("red", "blue"), camera_hz: float = 30.0,
                 world: WorldConfig | None = None, jpeg_quality: int = 0) -> None:
        world = world or load_world()
        spec = kinematic_spec(world)
        q0 = np.asarray(world.panda.neutral, float)
        self.node = node
        self.arms = arms
        self.camera_hz = camera_hz
        self.stop = threading.Event()
        self.robots = {a: KinematicRobot(a, spec, q0) for a in arms}
        for r in self.robots.values():
            r.connect()
        self.channels = {a: ArmChannel(node, r, a) for a, r in self.robots.items()}
        self.steps = self.steps_skipped = self.images = 0
        self._cams = {a: node.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm=a) for a in arms}
        frames = make_frames(4)
        #: 1-100: the frames go as JPEG of that quality (a camera stream that fits a slow link); 0: RGB8
        self.jpeg_quality = int(jpeg_quality)
        self._frames = {a: [self._image(a, f, self.jpeg_quality) for f in frames] for a in arms}

    @staticmethod
    def _image(arm: str, data: bytes, jpeg_quality: int = 0) -> camera_pb2.CameraImage:
        m = camera_pb2.CameraImage(width=W, height=H, step=W * 3, encoding=camera_pb2.CameraImage.RGB8, data=data)
        if jpeg_quality > 0:
            rgb = np.frombuffer(data, np.uint8).reshape(H, W, 3)
            m.encoding, m.step, m.data = camera_pb2.CameraImage.JPEG, 0, jpeg_bytes(rgb, jpeg_quality)
        m.intrinsics.width, m.intrinsics.height = W, H
        m.intrinsics.fx = m.intrinsics.fy = 600.0
        m.intrinsics.cx, m.intrinsics.cy = W / 2, H / 2
        m.extrinsics.parent_frame_id = f"{arm}/tcp"
        m.extrinsics.child_frame_id = f"{arm}/camera"
        m.extrinsics.pose.orientation.w = 1.0
        m.header.frame_id = f"{arm}/camera"
        return m

    def _camera_loop(self) -> None:
        """Both arms' images every 1/camera_hz wall s; frames late by more than a period are dropped."""
        period = 1.0 / self.camera_hz
        t_next, k = time.monotonic(), 0
        while not self.stop.is_set():
            stamp_ns = self.node.clock.now_ns()
            for arm, pub in self._cams.items():
                msg = self._frames[arm][k % len(self._frames[arm])]
                msg.header.stamp_ns = stamp_ns
                pub.put(msg)
                self.images += 1
            k += 1
            t_next += period
            if t_next < time.monotonic() - period:  # fell behind: drop, as a camera does, never burst
                t_next = time.monotonic()
            self.stop.wait(max(0.0, t_next - time.monotonic()))

    def run(self) -> None:
        """The control loop (this thread) and the camera thread, until :attr:`stop`."""
        sys.setswitchinterval(2e-4)  # as the real gateway: the intake thread gets the GIL quickly
        cam = threading.Thread(target=self._camera_loop, name="synthetic-camera", daemon=True)
        if self.camera_hz > 0:
            cam.start()
        dt = CONTROL_PERIOD_S
        n_slow, n_status = int(round(0.02 / dt)), int(round(1.0 / dt))
        chans = list(self.channels.values())
        robots = list(self.robots.values())
        t_next = time.monotonic()
        step = 0
        try:
            while not self.stop.is_set():
                stamp_ns = (step + 1) * int(round(dt * 1e9))
                self.node.clock.update(stamp_ns)
                for r in robots:
                    r.set_time(stamp_ns)
                for ch in chans:
                    ch.control_step()
                    ch.publish_joint_state(stamp_ns)
                if step % n_slow == 0:
                    for ch in chans:
                        ch.publish_gripper_state(stamp_ns)
                        ch.publish_motion_state(stamp_ns)
                if step % n_status == 0:
                    for ch in chans:
                        ch.publish_status(phase="running")
                step += 1
                self.steps += 1
                t_next += dt
                now = time.monotonic()
                if now - t_next > MAX_LAG_STEPS * dt:
                    skipped = int((now - t_next) / dt)
                    self.steps_skipped += skipped
                    step += skipped
                    t_next = now
                elif t_next > now:
                    time.sleep(t_next - now)
        finally:
            self.stop.set()
            if cam.is_alive():
                cam.join(timeout=5.0)
            for ch in chans:
                ch.close()


def process_argv(router: str, cell: str, camera_hz: float = 30.0, jpeg_quality: int = 0) -> list[str]:
    """The command line of a synthetic cell process (:func:`main`) on ``router``."""
    return [sys.executable, "-m", "pickbus.testing.synthetic_cell", "--router", router, "--cell", cell,
            "--camera-hz", str(camera_hz), "--jpeg-quality", str(jpeg_quality)]


def main(argv: list[str] | None = None) -> int:
    """Both arms of a synthetic cell on ``--router`` until SIGTERM."""
    from pickbus.bus.config import BusConfig

    ap = argparse.ArgumentParser(prog="python -m pickbus.testing.synthetic_cell", description=__doc__.split("\n")[0])
    ap.add_argument("--router", required=True, help="the router endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--cell", required=True, help="the cell name")
    ap.add_argument("--camera-hz", type=float, default=30.0, help="images per camera and second")
    ap.add_argument("--jpeg-quality", type=int, default=0, help="JPEG of this quality (1-100; 0: raw RGB8)")
    args = ap.parse_args(argv)
    cell: list[SyntheticCell] = []
    signal.signal(signal.SIGTERM, lambda *_: cell[0].stop.set() if cell else sys.exit(0))
    with Node(f"bridge-{args.cell}", BusConfig(cell=args.cell, connect=(args.router,)), clock=False) as node:
        cell.append(SyntheticCell(node, ("red", "blue"), args.camera_hz, jpeg_quality=args.jpeg_quality))
        cell[0].run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
