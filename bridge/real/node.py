"""``pickbus gateway``: one real Panda / FR3 (libfranka) on the bus, speaking what the sim speaks.

The same :class:`~bridge.arm_channel.ArmChannel` as the sim: the same keys, checks,
refusals and lease. Neither the bus nor the gripper reaches the 1 kHz loop:

- ``--control process`` (the default): the loop runs in its own process
  (:mod:`.control_proc`: libfranka's joint-position control, the tracker, the goals it was given;
  each cycle only read, take goals, watchdog, tick, write); checked goals go to it over a pipe the
  moment the intake thread (or, for a stop, the Zenoh callback) has them (:class:`.proc_robot.GoalPipe`),
  its state comes back through shared memory; ``--control thread``: the loop is a thread of
  this process, each cycle :meth:`ArmChannel.control_step` (pylibfranka holds the GIL in
  ``readOnce``, so the bus side and the loop delay each other); cycles the robot reports as late
  are counted ``missed_cycles`` in both;
- the publisher (the main thread) puts joint state at 500 Hz, gripper and motion state at 50 Hz
  and the status at 1 Hz from the latest observation. In process mode it is woken by the control
  process after every state it writes (a wake pipe, no polling sleep), takes its phase changes and
  recovery answers, mirrors its state into the channel and publishes every second state the
  moment it is read (a state the robot reported reaches the bus within about a cycle, not up to a
  publishing period later); in thread mode it runs on a 2 ms timer;
- scheduling: the control loop (its process, or its thread) asks for SCHED_FIFO at
  ``--rt-priority`` (default 80), the bus side at half of it; where that is not permitted the
  gateway falls back to a lower nice value or the default and logs what it got (``scheduling``);
- the channel's intake thread and gripper worker (checks, command results, blocking hand calls;
  the hand itself in its own process).

Phases, each change logged ``from -> to (why)``: ``connecting`` -> ``idle`` (connected, state read)
-> ``running`` (in control) -> ``fault`` (a reflex: motion commands are refused NOT_READY until
recovered; or a lost connection: reconnect attempts every second) -> ``recovering`` (a ``recover``
command on ``robot/<arm>/recover``: libfranka's automatic error recovery, then control restarts:
``running``; answered on ``command_result`` once done, refused NOT_READY with the reason when the
recovery fails) -> ``stopped``. A ``recover`` while running is accepted (nothing to clear). The service's and
the arm's status are FAULT with the reason while in ``fault``, and carry ``bridge_kind: real``.

Time: there is no sim clock on a real cell, so the bus clock is wall time and every stamp is the
wall time at which the robot's state was read.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

from pickbus import faults
from bridge import limits
from bridge.arm_channel import ArmChannel
from bridge.real.config import ConfigError, GatewayConfig, load_config, spec_for
from bridge.real.settings import GatewaySettings
from bridge.real.control_proc import REFLEX
from pickbus.sched import raise_priority
from bridge.real.proc_robot import GoalPipe, ProcessRobot, TrackerProxy
from bridge.real.robot import FrankaRobot, RobotFault
from pickbus.bus import keys
from pickbus.bus.lockstep import refuse_lockstep
from pickbus.errors import PickbusError
from pickbus.log import kv
from pickbus.service import ServiceRuntime
from pickbus.v1 import common_pb2, robot_pb2
from pickbus.world.config import load_world

HELP = "Run the libfranka gateway: a real Panda/FR3 (or franky-sim) on the bus with the sim's API."

__all__ = ["Gateway", "add_arguments", "run", "HELP", "PHASES"]

PHASES = ("connecting", "idle", "running", "fault", "recovering", "stopped")
#: wall seconds a ``recover`` command waits for the control thread's recovery
RECOVER_TIMEOUT_S = 30.0


#: the settings this verb reads (``pickbus config``)
SETTINGS = GatewaySettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    GatewaySettings.add_arguments(parser)


class Gateway:
    """The phase machine, the control thread and the publisher for one arm."""

    def __init__(self, rt: ServiceRuntime, cfg: GatewayConfig, arm: str, lease: str = "",
                 world_path: str | None = None, control: str = "process") -> None:
        self.rt = rt
        self.cfg = cfg
        self.arm = arm
        self.lease = lease
        world = load_world(Path(world_path)) if world_path else load_world()
        self.control = control
        spec = spec_for(cfg, world)
        self.robot: FrankaRobot | ProcessRobot = ProcessRobot(cfg, spec, arm) if control == "process" \
            else FrankaRobot(cfg, spec, arm)
        self.phase = "connecting"
        self.reason = ""
        self.channel: ArmChannel | None = None
        self._proxy: TrackerProxy | None = None
        self._lock = threading.Lock()
        self._recover_lock = threading.Lock()
        self._recover_req = threading.Event()
        self._recover_done = threading.Event()
        self._recover_verdict = limits.OK
        self._seen: dict[str, int] = {}   # process mode: the control process's counters already counted
        self._gone = False
        self._t_slow = self._t_status = 0.0

    # -- phases --------------------------------------------------------------------------------
    def _to(self, phase: str, why: str) -> None:
        with self._lock:
            if phase == self.phase and why == self.reason:
                return
            self.rt.log.info(f"{self.phase} -> {phase} ({why})",
                             extra=kv(arm=self.arm, phase_from=self.phase, phase_to=phase, why=why))
            self.phase, self.reason = phase, why
        if self.channel is not None:
            self.channel.publish_status(self.phase, self.fault)
        self.rt.node.publish_status_now()

    @property
    def fault(self) -> str:
        """The fault's reason while in ``fault`` or still ``connecting`` after a failure, else ''."""
        return self.reason if self.phase == "fault" or (self.phase == "connecting" and self.reason) else ""

    def status(self) -> common_pb2.ServiceStatus:
        """The gateway's service status: FAULT with the reason in a fault, the phase, bridge_kind real."""
        S = common_pb2.ServiceStatus
        extra = self.channel.counters.snapshot().items() if self.channel else ()
        held = self.channel.degraded_reason() if self.channel else ""
        state = S.FAULT if self.fault else S.DEGRADED if held else S.RUNNING
        msg = self.rt.node.status_message(state=state, phase=self.phase,
                                          last_error=self.fault or self.robot.last_error, extra=extra)
        msg.state_reason = "; ".join(r for r in (self.fault, held) if r)
        msg.bridge_kind = self.robot.kind
        return msg

    # -- connecting ----------------------------------------------------------------------------
    def _connect(self) -> bool:
        while not self.rt.stop.is_set():
            t0 = time.monotonic()
            try:
                self.robot.connect()
                self.robot.observe()
            except RobotFault as e:
                self._to("connecting", f"cannot connect: {e}")
                self.rt.stop.wait(1.0)
                continue
            self.rt.node.counters.inc("connects")
            self.rt.node.counters.inc("connect_ms", int(round(1e3 * (time.monotonic() - t0))))
            self._to("idle", f"connected to {self.cfg.robot_ip} ({self.cfg.model}) in {time.monotonic() - t0:.3f} s")
            return True
        return False

    # -- control thread ------------------------------------------------------------------------
    def _control_loop(self) -> None:
        """Thread mode: the 1 kHz loop in a thread of this process (see :mod:`.control_proc` for the other)."""
        ch, robot = self.channel, self.robot
        if ch is None or not isinstance(robot, FrankaRobot):
            return
        period = robot.spec.control_period_s
        self.rt.log.info("control thread scheduling", extra=kv(scheduling=raise_priority(self.cfg.rt_priority)))
        while not self.rt.stop.is_set():
            if self.phase == "fault":
                self._in_fault(ch)
                continue
            try:
                robot.start_control()
                ch.observe_only()
                ch.tracker.hold(robot.q_d)
                self._to("running", f"joint-position control ({self.cfg.control_mode})")
                moving = False
                while not self.rt.stop.is_set():
                    ch.control_step()
                    if ch.tracker.active != moving:
                        moving = ch.tracker.active
                        if moving and REFLEX.fire():
                            robot.stop_control()
                            raise RobotFault("reflex", "injected reflex (fault point gateway.reflex)")
                    late = robot.last_period_s
                    ch.counters.inc("cycles")
                    if late > 1.5 * period:
                        ch.counters.inc("missed_cycles", int(round(late / period)) - 1)
            except RobotFault as e:
                robot.fault(str(e))
                ch.counters.inc(f"fault_{e.kind}")
                self._to("fault", str(e))
        robot.stop_control()

    def recover_command(self) -> limits.Verdict:
        """A ``recover`` command (the channel's intake thread): recovery runs on the control thread;
        the verdict once it is done."""
        if self.phase == "running" and self.robot.ready:
            return limits.Verdict(limits.OK.code, "nothing to recover: running")
        if self.phase != "fault":
            return limits.Verdict(robot_pb2.NOT_READY, f"cannot recover while {self.phase}: {self.reason}")
        with self._recover_lock:
            self._recover_done.clear()
            if isinstance(self.robot, ProcessRobot) and self.robot.ctl is not None:
                self.robot.ctl.send("recover")   # the control process answers "recovered"
            else:
                self._recover_req.set()
            if not self._recover_done.wait(RECOVER_TIMEOUT_S):
                self._recover_req.clear()
                return limits.Verdict(robot_pb2.NOT_READY, f"recovery did not finish within {RECOVER_TIMEOUT_S:g} s")
            return self._recover_verdict

    def _recover(self) -> None:
        """libfranka's automatic error recovery (control thread, in a fault); sets the verdict."""
        self._recover_req.clear()
        self._to("recovering", "recover command: libfranka automatic error recovery")
        try:
            self.robot.recover()
            self._recover_verdict = limits.OK
            self.rt.node.counters.inc("recoveries")
        except RobotFault as e:
            self._recover_verdict = limits.Verdict(robot_pb2.NOT_READY, f"recovery failed: {e}")
            self._to("fault", f"recovery failed: {e}")
        self._recover_done.set()

    def _in_fault(self, ch: ArmChannel) -> None:
        """Keep the state fresh while in a fault; recover when asked; reconnect after a lost connection."""
        if self._recover_req.is_set():
            self._recover()
            return
        try:
            ch.observe_only()
        except RobotFault as e:
            self.robot.disconnect()
            self.rt.stop.wait(1.0)
            try:
                self.robot.connect()
                ch.observe_only()
            except RobotFault:
                return
            self._to("idle", f"reconnected after: {e}")
            return
        self.rt.stop.wait(0.01)

    # -- control process: the relay between it and the channel -------------------------------
    def _relay_once(self) -> None:
        """Process mode (the publisher, after each wake): take the control process's phases and
        recovery answers, its counters, and notice when it is gone."""
        ch, robot = self.channel, self.robot
        if ch is None or not isinstance(robot, ProcessRobot) or robot.ctl is None:
            return
        seen = self._seen
        ctl = robot.ctl
        if ctl.conn.poll():
            for ev in ctl.events():
                if ev[0] == "phase":
                    _, phase, why = ev
                    if phase == "fault":
                        robot.fault_reason = robot.last_error = why
                        ch.counters.inc(f"fault_{why.split(':')[0]}")
                    elif phase == "running":
                        robot.fault_reason = ""
                    self._to(phase, why)
                elif ev[0] == "recovered":
                    ok, text = bool(ev[1]), str(ev[2])
                    self._recover_verdict = limits.Verdict(limits.OK.code, text) if ok \
                        else limits.Verdict(robot_pb2.NOT_READY, text)
                    if ok:
                        self.rt.node.counters.inc("recoveries")
                    self._recover_done.set()
        for k, v in robot.counters.items():
            if v != seen.get(k, 0):
                ch.counters.inc(k, v - seen.get(k, 0))
                seen[k] = v
        if not self._gone and not ctl.proc.is_alive():
            self._gone = True
            robot.fault_reason = robot.last_error = f"the control process exited ({ctl.proc.exitcode})"
            self._to("fault", robot.fault_reason)

    def _mirror(self) -> None:
        """Process mode: the control process's latest state into the channel (observation, reference,
        motion state) from shared memory."""
        ch, robot, proxy = self.channel, self.robot, self._proxy
        if ch is None or proxy is None or not isinstance(robot, ProcessRobot) or robot.ctl is None:
            return
        obs = robot.observe()
        proxy.update(robot.ref, robot.tracker_state, robot.active)
        ch.mirror(obs)

    # -- main: publisher -----------------------------------------------------------------------
    def _publish_slow(self, ch: ArmChannel, now: float, stamp: int) -> None:
        """Gripper and motion state at 50 Hz, the status at 1 Hz (``now``: monotonic s)."""
        if now - self._t_slow >= keys.GRIPPER_STATE.period_s:
            ch.publish_gripper_state(stamp)
            ch.publish_motion_state(stamp)
            self._t_slow = now
        if now - self._t_status >= keys.ROBOT_STATUS.period_s:
            ch.publish_status(self.phase, self.fault)
            self._t_status = now

    def _publish_timer(self, ch: ArmChannel) -> None:
        """Thread mode: the latest observation on a 500 Hz timer."""
        n_state = keys.JOINT_STATE.period_s
        while not self.rt.stop.is_set():
            now = time.monotonic()
            stamp = ch.last_observation.stamp_ns
            ch.publish_joint_state(stamp)
            self._publish_slow(ch, now, stamp)
            self.rt.stop.wait(max(0.0, n_state - (time.monotonic() - now)))

    def _publish_process(self, ch: ArmChannel, robot: ProcessRobot) -> None:
        """Process mode: woken by each state the control process writes; every second state (500 Hz
        at the robot's 1 kHz) goes on the bus the moment it is read. Without states (a fault, a
        control process gone) the latest one still goes out every publishing period."""
        n_state = keys.JOINT_STATE.period_s
        t_pub = 0.0
        while not self.rt.stop.is_set() and robot.ctl is not None:
            robot.ctl.wait_state(n_state)
            self._relay_once()
            self._mirror()
            now = time.monotonic()
            if now - t_pub >= 0.75 * n_state:   # 1.5 ms: every second 1 kHz state, not every one
                stamp = ch.last_observation.stamp_ns
                ch.publish_joint_state(stamp)
                t_pub = now
                self._publish_slow(ch, now, stamp)

    def run(self) -> None:
        if not self._connect():
            return
        self.channel = ch = ArmChannel(self.rt.node, self.robot, self.arm)
        ch.recover_handler = self.recover_command
        if isinstance(self.robot, ProcessRobot) and self.robot.ctl is not None:
            # the channel's tracker and goal queue are the control process's: its reference and motion
            # state mirrored, checked goals sent to it at once
            self._proxy = TrackerProxy(ch.last_observation.q)
            ch.delegate_control(self._proxy, GoalPipe(self.robot.ctl))
        if self.lease:
            ch.hold_lease(self.lease.format(arm=self.arm))
        control: threading.Thread | None = None
        if isinstance(self.robot, ProcessRobot) and self.robot.ctl is not None:
            self.rt.log.info("control process scheduling", extra=kv(scheduling=self.robot.ctl.scheduling))
            self._publish_process(ch, self.robot)
        else:
            control = threading.Thread(target=self._control_loop, name=f"control-{self.arm}", daemon=True)
            control.start()
            self._publish_timer(ch)
        if control is not None:
            control.join(timeout=5.0)
        ch.close()
        self.robot.disconnect()
        self._to("stopped", "asked to stop")


def run(ns: argparse.Namespace) -> int:
    refuse_lockstep("pickbus gateway")
    try:
        args = GatewaySettings.from_args(ns)
        cfg = load_config(args.config, robot_ip=args.robot_ip, model=args.model, control_mode=args.control_mode,
                          realtime_ignore=args.realtime_ignore, gripper=args.gripper,
                          external_torque=args.external_torque, rt_priority=args.rt_priority)
    except (ConfigError, OSError) as e:
        raise SystemExit(f"pickbus gateway: {e}")
    holder: list[Gateway] = []

    def status() -> common_pb2.ServiceStatus:
        if not holder:  # asked before the gateway exists
            return common_pb2.ServiceStatus(service="gateway", state=common_pb2.ServiceStatus.STARTING,
                                            bridge_kind="real")
        return holder[0].status()

    # pylibfranka holds the GIL in its blocking calls (readOnce waits for the robot's next state):
    # a short switch interval hands the bus threads the GIL between cycles, not 5 ms late
    sys.setswitchinterval(2e-4)
    try:
        faults.check("gateway.")
    except PickbusError as e:
        raise SystemExit(f"pickbus gateway: {e}")
    # the bus side (this thread, and Zenoh's and the channel's threads started after it) at half the
    # control loop's priority: a command's intake and the state's publishing are on the motion's path
    bus_sched = raise_priority(cfg.rt_priority // 2)
    with ServiceRuntime("gateway", args, clock=False, status_fn=status) as rt:
        rt.log.info("bus side scheduling", extra=kv(scheduling=bus_sched))
        gw = Gateway(rt, cfg, args.arm, args.lease, args.world, args.control)
        holder.append(gw)
        gw.run()
    return 0
