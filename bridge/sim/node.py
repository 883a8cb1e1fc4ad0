"""``pickbus sim``: the MuJoCo challenge world on the bus, speaking only what the robot speaks.

Publishes at the key table's rates (:mod:`pickbus.bus.keys`, rounded to whole physics steps),
per arm (``pickbus/<cell>/robot/<arm>/...``): ``joint_state`` (500 Hz sim time: every step at the
default 2 ms step), ``gripper_state`` and ``motion_state`` (50 Hz; a motion phase change at once), ``camera/image`` (800x448 RGB8
or JPEG, with intrinsics) at the world's camera rate (30 Hz sim time; a frame no subscriber matches
is not rendered, counted ``camera_unwatched``, nor with camera demand on, the lockstep default, one
no consumer asked for, counted ``camera_undemanded``: :mod:`.demand`), ``command_result`` per command, ``status`` (1 Hz).
Commands also on ``joint_stream`` (streamed targets, braking 100 ms of sim time after the last).
Per cell: ``clock`` (250 Hz: every 2nd step) and ground truth on ``sim/truth`` (10 Hz) for the
referee and tests only. With ``--mid-camera``, the fixed middle camera (``world.mid_camera``: the
course's depth camera at world (0.8, 0, 0.5)) on ``sim/mid/image`` (640x480 RGB8) and
``sim/mid/depth`` (DEPTH_32FC1, m along the optical axis) at ``mid_camera.rate_hz`` (10 Hz sim
time; ``--mid-rate``), each rendered only while a subscriber matches it (else counted
``mid_camera_unwatched``); a sensor like the arm cameras (no realism effects), not truth.
Accepts ``joint_target``, ``joint_trajectory``, ``stop``, ``gripper_command`` (see
:mod:`bridge.arm_channel`).

Realism (``--realism typical|harsh``, :mod:`.realism`): the camera frames as a webcam driver gives
them (noise, motion blur, light level, lens distortion in the published intrinsics, JPEG, arrival
30-80 ms after the exposure stamp, a dropped frame now and then), noisy robot readings, varied
block friction and mass and a drifting turntable; hidden from the services like ``--perturb``.

Pacing: ``--speed 1`` real time, ``--speed 4`` four times faster, ``--speed max`` as fast as the
machine goes; ``--pace perception`` also holds sim time while perception is a frame behind
(:mod:`.pacing`). The published clock is what every service sleeps on.
"""

from __future__ import annotations

import argparse
import collections
import os
import threading
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import numpy as np  # noqa: E402

from bridge.arm_channel import ArmChannel  # noqa: E402
from bridge.sim.digest import CommandDigest  # noqa: E402
from bridge.sim.demand import CameraDemands, demand_on  # noqa: E402
from bridge.sim.lockstep import LockstepCoordinator  # noqa: E402
from bridge.sim.pacing import PerceptionPacer  # noqa: E402
from bridge.sim.physics import SimCell  # noqa: E402
from bridge.sim.realism.sim import SimRealism  # noqa: E402
from bridge.sim.robot import SimRobot  # noqa: E402
from bridge.sim.settings import SimSettings  # noqa: E402
from pickbus.bus import keys  # noqa: E402
from pickbus.bus import lockstep as lockstep_clock  # noqa: E402
from pickbus.bus.transforms import pose_from_matrix, pose_from_pq  # noqa: E402
from pickbus.geometry import quat_xyzw_from_wxyz  # noqa: E402
from pickbus.log import kv  # noqa: E402
from pickbus.service import ServiceRuntime  # noqa: E402
from pickbus.image_codec import encode_rgb  # noqa: E402
from pickbus.v1 import camera_pb2, common_pb2, perception_pb2, sim_pb2  # noqa: E402
from pickbus.world.config import WorldConfig, load_world  # noqa: E402

HELP = "Run the MuJoCo challenge world and bridge it onto the bus (joint state, gripper, cameras, clock)."

__all__ = ["SimBridge", "add_arguments", "run", "HELP"]


#: the settings this verb reads (``pickbus config``)
SETTINGS = SimSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    SimSettings.add_arguments(parser)


#: lockstep: the periodic rate of gripper and motion state (Hz sim time), besides every change
LOCKSTEP_STATE_HZ = lockstep_clock.STATE_HZ
#: lockstep: the rate of the clock key (Hz sim time; the key table's 250 Hz in realtime). The
#: participants' clocks are set by the releases; the clock key is for those who only listen (the
#: recorder's receive times, ``pickbus status``, the match's watcher), and at 250 Hz its puts were
#: 60 % of the sim's and 12 s of a 240 s match's wall time
LOCKSTEP_CLOCK_HZ = 50.0


class SimBridge:
    """The sim loop: step physics, run each arm's channel, publish at the configured rates."""

    def __init__(self, rt: ServiceRuntime, world: WorldConfig, args: SimSettings) -> None:
        self.rt = rt
        self.world = world
        self.args = args
        self.teams = args.teams   # checked by SimSettings: one or more of keys.ARMS
        self.cell = SimCell(world, seed=args.seed, teams=self.teams, camera=args.camera, perturb=args.perturb,
                            timestep=args.timestep or world.sim.timestep)
        node = rt.node
        # the loop's puts go out from a thread of their own, in order (pickbus.bus.sender): through
        # the router each costs 0.07-0.2 ms, which the physics would otherwise wait for
        node.defer_puts()
        self.realism = SimRealism(self.cell, world, args.seed, args.realism, self.teams)
        #: realism: frames exposed, waiting for their arrival time (ns sim time), per arm, in order
        self._pending: dict[str, collections.deque[tuple[int, camera_pb2.CameraImage]]] = {
            t: collections.deque() for t in self.teams}
        self.robots = {t: SimRobot(self.cell, t, world, self.realism.robot(t)) for t in self.teams}
        for r in self.robots.values():
            r.connect()
        lockstep = args.clock == "lockstep"
        self.channels = {t: ArmChannel(node, r, t, synchronous=lockstep) for t, r in self.robots.items()}
        self.digest = CommandDigest(lambda: int(round(self.cell.time * 1e9)), args.command_log,
                                    until_ns=int(args.match_duration * 1e9))
        for t, ch in self.channels.items():
            ch.on_command = self.digest.taker(t)
        if args.lease:
            for t, ch in self.channels.items():
                ch.hold_lease(args.lease.format(arm=t))
        self.pub_clock = node.publisher(keys.CLOCK, common_pb2.Clock)
        self.pub_truth = node.publisher(keys.SIM_TRUTH, sim_pb2.SimTruth)
        self.pub_overview = node.publisher(keys.OVERVIEW_IMAGE, camera_pb2.CameraImage)
        mid_rate = args.mid_rate   # Hz sim time; 0: no middle camera
        mid_on = bool(args.mid_camera or mid_rate)
        self.mid_rate: float = (mid_rate or world.mid_camera.rate_hz) if mid_on else 0.0
        self.pub_mid = (node.publisher(keys.MID_IMAGE, camera_pb2.CameraImage),
                        node.publisher(keys.MID_DEPTH, camera_pb2.CameraImage)) if self.mid_rate > 0 else None
        self.pub_cam = {t: node.publisher(keys.CAMERA_IMAGE, camera_pb2.CameraImage, arm=t)
                        for t in self.teams}
        self.cam_rate = args.camera_rate or world.camera.rate_hz
        self.demands = CameraDemands(node, self.teams, demand_on(args.camera_demand, args.clock))
        self.lockstep: LockstepCoordinator | None = None
        if lockstep:
            declared = lockstep_clock.for_arms(args.lockstep_participants, self.teams)
            self.lockstep = LockstepCoordinator(node, declared, args.lockstep_grace, args.lockstep_heartbeat,
                                                until_ns=int(args.match_duration * 1e9))
        self.pacer = (PerceptionPacer(node, self.teams, args.pace_timeout)
                      if args.pace == "perception" and self.lockstep is None else None)
        if self.pacer is not None:
            for ch in self.channels.values():
                ch.on_stop = self.pacer.interrupt   # a brake waits for no camera frame
        self.rtf = 0.0
        self._fixtures: sim_pb2.SimTruth | None = None   # the truth's fixed part (_truth_fixtures)
        #: wall seconds of the loop by part (``sim stopped`` logs them: pickbus bench speed): physics,
        #: arm-camera rendering, the lockstep barrier, and the whole loop (the rest is publishing)
        self.timing = {"physics_s": 0.0, "render_s": 0.0, "barrier_s": 0.0, "loop_s": 0.0, "frames": 0.0}
        if self.pub_mid is not None:  # the middle camera's renders apart (``render_s`` is the arm cameras')
            self.timing["mid_render_s"] = 0.0

    def _camera_msg(self, team: str, rgb: np.ndarray, stamp_ns: int) -> camera_pb2.CameraImage:
        fx, fy, cx, cy, w, h = self.cell.camera_intrinsics(team)
        msg = camera_pb2.CameraImage(width=w, height=h)
        msg.header.stamp_ns = stamp_ns
        msg.header.frame_id = f"{team}/camera"
        enc = self.args.camera_encoding
        fx_cam = self.realism.camera(team)
        if fx_cam is not None:  # a webcam: JPEG at its quality, the lens distortion in the calibration
            msg.encoding = camera_pb2.CameraImage.JPEG
            msg.data = fx_cam.encode(rgb)
        else:
            msg.encoding, msg.data, msg.step = encode_rgb(rgb, enc, self.args.jpeg_quality)
        msg.intrinsics.CopyFrom(camera_pb2.CameraIntrinsics(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy,
                                                            distortion=fx_cam.distortion if fx_cam else ()))
        # the nominal calibration, as a real robot's calibration file would say (perturbations stay hidden)
        T = self.world.T_ee_camera
        msg.extrinsics.parent_frame_id = f"{team}/tcp"
        msg.extrinsics.child_frame_id = f"{team}/camera"
        msg.extrinsics.pose.CopyFrom(pose_from_matrix(T))
        return msg

    def _render(self, team: str) -> np.ndarray:
        """An arm camera's frame (its time counted ``render_s``)."""
        t0 = time.perf_counter()
        rgb = self.cell.render_camera(team)
        self.timing["render_s"] += time.perf_counter() - t0
        self.timing["frames"] += 1
        return rgb

    def _expose(self, team: str, stamp_ns: int) -> None:
        """Realism: render and expose ``team``'s frame now (stamped now), to arrive after its latency."""
        cam = self.realism.camera(team)
        if cam is None:  # realism off: frames go out as rendered (the loop's other branch)
            return
        arrive = cam.delivery_time(self.cell.time)
        if arrive is None:
            self.rt.node.counters.inc("camera_dropped")
            return
        rgb = self.realism.expose(team, self._render(team))
        # stamp 0 means "stamp on put" to the publisher: the frame exposed at t = 0 says 1 ns
        self._pending[team].append((int(round(arrive * 1e9)), self._camera_msg(team, rgb, max(1, stamp_ns))))

    def _deliver(self, stamp_ns: int) -> None:
        """Realism: publish the frames whose arrival time has come (pacing waits here, per frame)."""
        for t, queue in self._pending.items():
            while queue and queue[0][0] <= stamp_ns:
                _, msg = queue.popleft()
                if self.pacer is not None:
                    self.pacer.before_frame(t, self.rt.stop)
                self.pub_cam[t].put(msg)
                if self.pacer is not None:
                    self.pacer.frame_sent(t, msg.header.stamp_ns)

    def _mid_msg(self, stamp_ns: int, data: bytes, depth: bool) -> camera_pb2.CameraImage:
        """One middle-camera frame (RGB8 or DEPTH_32FC1) with its intrinsics and T_world_camera."""
        fx, fy, cx, cy, w, h = self.cell.mid_camera_intrinsics()
        E = camera_pb2.CameraImage
        msg = E(width=w, height=h, step=w * (4 if depth else 3), encoding=E.DEPTH_32FC1 if depth else E.RGB8,
                data=data)
        msg.header.stamp_ns = stamp_ns
        msg.header.frame_id = "mid_camera"
        msg.intrinsics.CopyFrom(camera_pb2.CameraIntrinsics(width=w, height=h, fx=fx, fy=fy, cx=cx, cy=cy))
        msg.extrinsics.parent_frame_id = "world"
        msg.extrinsics.child_frame_id = "mid_camera"
        msg.extrinsics.pose.CopyFrom(pose_from_matrix(self.world.T_world_mid_camera))
        return msg

    def _publish_mid(self, stamp_ns: int) -> None:
        """The middle camera at ``stamp_ns``: RGB and depth, each rendered only if someone subscribes."""
        if self.pub_mid is None:
            return
        pub_rgb, pub_depth = self.pub_mid
        want_rgb, want_depth = pub_rgb.has_subscribers(), pub_depth.has_subscribers()
        counters = self.rt.node.counters
        if not (want_rgb or want_depth):
            counters.inc("mid_camera_unwatched")
            return
        t0 = time.perf_counter()
        rgb, depth = self.cell.render_mid(rgb=want_rgb, depth=want_depth)
        self.timing["mid_render_s"] += time.perf_counter() - t0
        if rgb is not None:
            counters.inc("mid_camera_rgb")
            pub_rgb.put(self._mid_msg(stamp_ns, np.ascontiguousarray(rgb).tobytes(), depth=False))
        if depth is not None:
            counters.inc("mid_camera_depth")
            pub_depth.put(self._mid_msg(stamp_ns, np.ascontiguousarray(depth, dtype="<f4").tobytes(), depth=True))

    def _truth_fixtures(self) -> sim_pb2.SimTruth:
        """The part of the truth that never moves (the seed, the platforms, the turntable's place)."""
        if self._fixtures is None:
            msg = sim_pb2.SimTruth(seed=self.args.seed, perturbed=self.cell.layout.perturbed)
            for pl in self.cell.layout.platforms.values():
                f = msg.fixtures.add(name=pl.name, pose=pose_from_pq(pl.centre, (0.0, 0.0, 0.0, 1.0)))
                f.size.x, f.size.y = pl.size
            tt = msg.fixtures.add(name="turntable",
                                  pose=pose_from_pq(self.cell.layout.turntable_centre, (0.0, 0.0, 0.0, 1.0)))
            tt.size.x = tt.size.y = 2 * self.world.turntable.radius
            self._fixtures = msg
        return self._fixtures

    def _truth_msg(self, stamp_ns: int) -> sim_pb2.SimTruth:
        msg = sim_pb2.SimTruth()
        msg.CopyFrom(self._truth_fixtures())
        msg.turntable_angle_rad = self.cell.turntable_angle()
        msg.turntable_speed_rad_s = self.cell.turntable_speed()
        msg.header.stamp_ns = stamp_ns
        msg.header.frame_id = "world"
        touching = self.cell.robot_contacts()
        for b in self.cell.truth():
            kind = perception_pb2.STATIC if b.kind == "static" else perception_pb2.DYNAMIC
            msg.blocks.add(block_id=self.world.block(b.block_id).name, kind=kind, team=b.team or "",
                           pose=pose_from_pq(b.pos, quat_xyzw_from_wxyz(b.quat)),
                           touching=touching.get(b.block_id, []))
        return msg

    def wait_for_services(self) -> bool:
        """Hold sim time at its start (publishing the clock and state) until the listed services are alive."""
        want = set(lockstep_clock.for_arms(self.args.wait_for, self.teams))
        if not want:
            return True
        end = time.monotonic() + self.args.wait_timeout
        stamp_ns = int(round(self.cell.time * 1e9))
        self.rt.node.clock.update(stamp_ns)
        alive: set[str] = set()  # the liveliness watch's view (with history: the tokens already there too)
        lock = threading.Lock()
        changed = threading.Event()  # a token came or went: look again at once, not at the next 0.2 s round

        def on_alive(name: str, up: bool) -> None:
            with lock:
                (alive.add if up else alive.discard)(name)
            changed.set()

        watch = self.rt.node.watch_alive("*", on_alive)
        missing = want
        try:
            while not self.rt.stop.is_set() and time.monotonic() < end:
                for ch in self.channels.values():  # state as it is; commands wait in the inbox until time runs
                    ch.publish_joint_state(stamp_ns)
                    ch.publish_gripper_state(stamp_ns)
                self.pub_clock.put(common_pb2.Clock(header=common_pb2.Header(stamp_ns=stamp_ns), sim_time_ns=stamp_ns,
                                                    paused=True))
                changed.clear()
                with lock:
                    missing = want - alive
                if not missing:
                    self.rt.log.info("all services alive: sim time starts", extra=kv(services=sorted(want)))
                    return True
                changed.wait(0.2)
        finally:
            watch.undeclare()
        self.rt.log.error("services not alive, giving up", extra=kv(missing=sorted(missing)))
        return False

    def run(self) -> None:
        cell, args = self.cell, self.args
        if not self.wait_for_services():
            return
        lock = self.lockstep
        if lock is not None and not lock.wait_joined(self.rt.stop, args.wait_timeout):
            return
        dt = cell.timestep

        def steps_per(hz: float) -> int:
            return max(1, int(round(1.0 / (hz * dt)))) if hz > 0 else 0

        def every(row: keys.KeySpec) -> int:  # steps between messages of a row
            return steps_per(1.0 / row.period_s)

        n_state = every(keys.JOINT_STATE) * args.state_decimation
        n_gripper, n_motion = every(keys.GRIPPER_STATE), every(keys.MOTION_STATE)
        if lock is not None:  # lockstep: gripper and motion state on change at once, else at 10 Hz (a
            # wait on them is a barrier per message: 50 Hz was 40 % of a match's releases)
            n_gripper = n_motion = steps_per(LOCKSTEP_STATE_HZ)
        n_clock, n_truth, n_status = every(keys.CLOCK), every(keys.SIM_TRUTH), every(keys.ROBOT_STATUS)
        if lock is not None:
            n_clock = steps_per(LOCKSTEP_CLOCK_HZ)
        n_cam = steps_per(self.cam_rate) if args.camera else 0
        n_over = steps_per(args.overview_rate)
        n_mid = steps_per(self.mid_rate)
        wall0 = time.monotonic()
        sim0 = cell.time
        rtf_wall, rtf_sim = wall0, sim0
        step = 0
        log = self.rt.log
        log.info("sim running", extra=kv(teams=list(self.teams), seed=args.seed, dt=dt,
                                          speed=args.speed or "max", camera=args.camera,
                                          realism=self.realism.summary()))
        t_loop = time.perf_counter()
        while not self.rt.stop.is_set():
            stamp_ns = int(round(cell.time * 1e9))
            self.rt.node.clock.update(stamp_ns)  # the sim owns time: its own stamps are sim time
            for ch in self.channels.values():
                if ch.synchronous:
                    ch.take_commands()
                ch.control_step()
            frame_step = bool(n_cam) and step % n_cam == 0
            if step % n_state == 0 or frame_step:  # a frame's joint state too: perception's pose is exact
                for ch in self.channels.values():
                    ch.publish_joint_state(stamp_ns)
            for ch in self.channels.values():
                if step % n_gripper == 0 or lock is not None:
                    ch.publish_gripper_state(stamp_ns, on_change=step % n_gripper != 0)
                # a motion's phase change at once (an arrival, a guard's stop), the progress at the rate
                ch.publish_motion_state(stamp_ns, on_change=step % n_motion != 0)
            if step % n_clock == 0:
                self.pub_clock.put(common_pb2.Clock(header=common_pb2.Header(stamp_ns=stamp_ns),
                                                    sim_time_ns=stamp_ns, real_time_factor=self.rtf))
            if frame_step:
                for t in self.teams:
                    if not self.demands.wanted(t, stamp_ns):  # no consumer asked for this frame
                        self.rt.node.counters.inc("camera_undemanded")
                    elif self.pub_cam[t].has_subscribers() and self.realism.camera(t) is not None:
                        self._expose(t, stamp_ns)
                    elif self.pub_cam[t].has_subscribers():  # nobody watching: do not spend a render
                        if self.pacer is not None:
                            self.pacer.before_frame(t, self.rt.stop)
                        self.pub_cam[t].put(self._camera_msg(t, self._render(t), stamp_ns))
                        if self.pacer is not None:
                            self.pacer.frame_sent(t, stamp_ns)
                    else:
                        self.rt.node.counters.inc("camera_unwatched")
            if self.realism.on:
                self._deliver(stamp_ns)
            if n_over and step % n_over == 0:
                rgb = cell.render_overview()
                h, w = rgb.shape[:2]
                m = camera_pb2.CameraImage(width=w, height=h, step=w * 3, encoding=camera_pb2.CameraImage.RGB8,
                                           data=rgb.tobytes())
                m.header.stamp_ns = stamp_ns
                m.header.frame_id = "overview"
                self.pub_overview.put(m)
            if n_mid and step % n_mid == 0:
                self._publish_mid(stamp_ns)
            if step % n_truth == 0:
                self.pub_truth.put(self._truth_msg(stamp_ns))
            if step % n_status == 0:
                now = time.monotonic()
                if now > rtf_wall:
                    self.rtf = (cell.time - rtf_sim) / (now - rtf_wall)
                rtf_wall, rtf_sim = now, cell.time
                for ch in self.channels.values():
                    ch.publish_status(phase="running")
            # the step from t runs while the participants handle t: its controls are set (the
            # commands they send at t are taken at the next step)
            released = lock if lock is not None and lock.due(stamp_ns) else None
            if released is not None:
                released.open(stamp_ns)
            t_bar = time.perf_counter()
            for r in self.robots.values():
                r.step_hand(dt)
            self.realism.step()
            cell.step()
            t_phys = time.perf_counter()
            if released is not None:
                released.wait(stamp_ns, self.rt.stop)
            t_end = time.perf_counter()
            self.timing["physics_s"] += t_phys - t_bar
            self.timing["barrier_s"] += t_end - t_phys
            self.timing["loop_s"] += t_end - t_loop
            t_loop = t_end
            step += 1
            if args.duration and cell.time - sim0 >= args.duration:
                break
            if args.speed > 0 and lock is None:
                ahead = (cell.time - sim0) / args.speed - (time.monotonic() - wall0)
                if ahead > 0.002:
                    time.sleep(ahead)
        for ch in self.channels.values():
            ch.close()
        snap = self.rt.node.counters.snapshot()
        counted: tuple[str, ...] = ("pace_waits", "pace_timeouts", "pace_interrupts", "camera_unwatched",
                                    "camera_undemanded", "camera_dropped")
        if self.pub_mid is not None:
            counted += ("mid_camera_rgb", "mid_camera_depth", "mid_camera_unwatched")
        if lock is not None:
            log.info("lockstep summary", extra=kv(**lock.summary()))
        log.info("sim stopped", extra=kv(sim_time=round(cell.time, 3), steps=step, clock=args.clock,
                                          command_hash=self.digest.hexdigest(), commands=self.digest.commands,
                                          cpu_s=round(time.process_time(), 2),
                                          **{k: round(v, 2) for k, v in self.timing.items()},
                                          physics_parts={k: round(v, 2) for k, v in cell.physics_parts().items()},
                                          wall=round(time.monotonic() - wall0, 3),
                                          **{k: snap.get(k, 0) for k in counted}))


def run(ns: argparse.Namespace) -> int:
    args = SimSettings.from_args(ns)
    world = load_world(Path(args.world)) if args.world else load_world()
    runtime: list[ServiceRuntime] = []
    bridge: list[SimBridge] = []

    def status() -> common_pb2.ServiceStatus:  # the service's own status says which bridge this is
        S = common_pb2.ServiceStatus
        if not runtime:  # a status asked for before the runtime is up
            return S(service="sim", state=S.STARTING, bridge_kind="sim")
        held = "; ".join(r for ch in (bridge[0].channels.values() if bridge else ()) if (r := ch.degraded_reason()))
        msg = runtime[0].node.status_message(state=S.DEGRADED if held else S.RUNNING)
        msg.state_reason = held
        msg.bridge_kind = "sim"
        return msg

    with ServiceRuntime("sim", args, clock=False, status_fn=status) as rt:
        runtime.append(rt)
        bridge.append(SimBridge(rt, world, args))
        bridge[0].run()
    return 0
