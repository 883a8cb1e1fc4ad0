"""The key table: the contract between pickbus services (key, type, rate, units, direction).

Every key is ``pickbus/<cell>/<service>/<topic>``. ``<service>`` is the role that owns the key
(``robot`` is whatever bridge speaks for the arms: the sim or a real gateway), ``<topic>`` may have
several chunks (``blue/joint_state``). A row whose template ends in ``{topic}`` stands for a family of
keys named by their user (a course script's own ROS topics: :data:`STRATEGY_ROS`). Liveliness tokens are ``pickbus/<cell>/alive/<instance>``.

Endpoints are declared from a row (``node.publisher(keys.JOINT_STATE, JointState, arm="blue")``):
the node builds the key with :meth:`KeySpec.expr` and refuses a message type the row does not carry
(:class:`~pickbus.errors.KeyTypeError`), so no key string is written anywhere else. Rates are
numbers (Hz on a time basis) that the sim loop publishes at. The key table in docs/reference/keys.md is generated
from :data:`KEYS` by ``pickbus docs`` (``pickbus keys --markdown`` prints it), and a test checks the two agree.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["KeySpec", "KeyParts", "KEYS", "key", "cell_keys", "split_key", "in_cell", "spec", "markdown_table",
           "ARMS", "ROOT", "BASES", "QOS", "from_bridge", "STATUS_STARTUP_S", "STATUS_STARTUP_PERIOD_S",
           "status_period_s"]

ROOT = "pickbus"
ARMS = ("red", "blue")
#: Time bases of a rate: ``sim`` (sim time only), ``bus`` (the bus clock: sim time under the sim,
#: wall time on a real robot), ``wall`` (wall time always).
BASES = ("sim", "bus", "wall")
#: Traffic classes of a key (:attr:`KeySpec.qos`), highest priority first; :mod:`pickbus.bus.endpoints`
#: maps them to Zenoh priorities.
QOS = ("control", "sensor", "data", "bulk")


class KeySpec(NamedTuple):
    """One row of the key table. ``template`` uses ``{cell}``, ``{arm}``, ``{service}`` and ``{topic}``
    (one or more chunks: ``vis/trace``; ``**`` for a subscriber of them all).

    msg_type: full protobuf type name (of the request, for a query).
    kind: ``pub`` (the producer publishes), ``sub`` (the producer subscribes: commands), ``query``
        (the producer answers), ``token`` (liveliness).
    rate_hz: nominal rate in Hz on ``basis`` time, or None when it is not periodic (``when`` says
        when: per command, on request, on change).
    reply_type: full protobuf type name of a query's response.
    qos: the publisher's traffic class, one of :data:`QOS`: ``control`` (commands and their
        answers: highest data priority, express, never batched behind images), ``sensor`` (joint and
        gripper state, the clock), ``data`` (the default), ``bulk`` (images: lowest priority, so a
        router's queues never hold a command behind a frame; in realtime their publishers drop on a
        congested link instead of blocking it, :func:`pickbus.bus.endpoints.drops_when_congested`).
    """

    name: str
    template: str
    msg_type: str
    kind: str
    rate_hz: float | None
    basis: str
    when: str
    producer: str
    units: str
    description: str
    reply_type: str = ""
    qos: str = "data"

    def expr(self, cell: str, arm: str | None = None, service: str | None = None, topic: str | None = None) -> str:
        """The concrete key expression in ``cell`` (``arm="*"`` for every arm, subscribers only)."""
        if "{arm}" in self.template:
            if arm not in ARMS and arm != "*":
                raise KeyError(f"key {self.name!r} needs an arm, one of {', '.join(ARMS)}; got {arm!r}")
        elif arm is not None:
            raise KeyError(f"key {self.name!r} ({self.template}) has no arm; got arm={arm!r}")
        if "{service}" in self.template:
            if not service:
                raise KeyError(f"key {self.name!r} needs a service name")
        elif service is not None:
            raise KeyError(f"key {self.name!r} ({self.template}) has no service; got service={service!r}")
        if "{topic}" in self.template:
            if not topic or any(not c for c in topic.split("/")):
                raise KeyError(f"key {self.name!r} needs a topic of non-empty chunks; got {topic!r}")
        elif topic is not None:
            raise KeyError(f"key {self.name!r} ({self.template}) has no topic; got topic={topic!r}")
        return self.template.format(cell=cell, arm=arm or "", service=service or "", topic=topic or "")

    @property
    def period_s(self) -> float:
        """Seconds between messages at the nominal rate; ValueError if the key has no rate."""
        if not self.rate_hz:
            raise ValueError(f"key {self.name!r} has no periodic rate ({self.when})")
        return 1.0 / self.rate_hz

    @property
    def rate_text(self) -> str:
        """The rate as the table prints it: ``50 Hz (bus time)``, ``250 Hz (sim time), every 2nd step``."""
        if self.rate_hz is None:
            return self.when
        text = f"{self.rate_hz:g} Hz ({self.basis} time)"
        return f"{text}, {self.when}" if self.when else text

    @property
    def type_text(self) -> str:
        return f"{self.msg_type} -> {self.reply_type}" if self.reply_type else self.msg_type


def _row(name: str, template: str, msg_type: str, kind: str, rate: tuple[float | None, str, str],
         producer: str, units: str, description: str, reply_type: str = "", qos: str = "data") -> KeySpec:
    hz, basis, when = rate
    if (hz is None) != (basis == "") or (basis and basis not in BASES):
        raise ValueError(f"key {name!r}: a rate needs a basis in {BASES}, no rate needs none")
    if qos not in QOS:
        raise ValueError(f"key {name!r}: qos {qos!r} is not one of {', '.join(QOS)}")
    return KeySpec(name, template, msg_type, kind, hz, basis, when, producer, units, description, reply_type, qos)


_ROBOT = "pickbus/{cell}/robot/{arm}"
_PERCEPTION = "pickbus/{cell}/perception/{arm}"
_ROBOT_SIDE = "sim | gateway"

CLOCK = _row("clock", "pickbus/{cell}/clock", "pickbus.v1.Clock", "pub", (250.0, "sim", "every 2nd step; 50 Hz under lockstep"), "sim",
             "ns", "Sim time; every service's bus clock follows it when present", qos="sensor")
JOINT_STATE = _row("joint_state", f"{_ROBOT}/joint_state", "pickbus.v1.JointState", "pub",
                   (500.0, "bus", "every physics step in the sim"), _ROBOT_SIDE, "rad, rad/s, N m",
                   "Measured joint positions, velocities, external torques, tracked reference", qos="sensor")
GRIPPER_STATE = _row("gripper_state", f"{_ROBOT}/gripper_state", "pickbus.v1.GripperState", "pub", (50.0, "bus", ""),
                     _ROBOT_SIDE, "m, m/s, N", "Finger width, grasp state", qos="sensor")
CAMERA_IMAGE = _row("camera_image", f"{_ROBOT}/camera/image", "pickbus.v1.CameraImage", "pub",
                    (30.0, "bus", "the world's camera.rate_hz"), "sim | camera", "px",
                    "Eye-in-hand image 800x448 with intrinsics (and distortion; a real camera: pickbus camera)",
                    qos="bulk")
CAMERA_DEMAND = _row("camera_demand", f"{_ROBOT}/camera/demand", "pickbus.v1.CameraDemand", "sub",
                     (None, "", "on change"), "sim", "ns",
                     "A consumer's demand for frames: with camera demand on (lockstep) the sim renders only then")
MOTION_STATE = _row("motion_state", f"{_ROBOT}/motion_state", "pickbus.v1.MotionState", "pub", (50.0, "bus", ""),
                    _ROBOT_SIDE, "rad, s", "Progress and arrival of the executing motion", qos="control")
COMMAND_RESULT = _row("command_result", f"{_ROBOT}/command_result", "pickbus.v1.CommandResult", "pub",
                      (None, "", "per command"), _ROBOT_SIDE, "-", "Accepted or refused (code + text)", qos="control")
ROBOT_STATUS = _row("robot_status", f"{_ROBOT}/status", "pickbus.v1.ServiceStatus", "pub", (1.0, "bus", ""),
                    _ROBOT_SIDE, "-", "Phase and counters: received, refused, decode errors, drops")
JOINT_TARGET = _row("joint_target", f"{_ROBOT}/joint_target", "pickbus.v1.JointTarget", "sub", (None, "", "any"),
                    "clients", "rad", "Go to a configuration (time-optimal, jerk-limited)", qos="control")
JOINT_TRAJECTORY = _row("joint_trajectory", f"{_ROBOT}/joint_trajectory", "pickbus.v1.JointTrajectory", "sub",
                        (None, "", "any"), "clients", "rad, s",
                        "Follow a time-parameterised trajectory (preempts the running one)", qos="control")
JOINT_STREAM = _row("joint_stream", f"{_ROBOT}/joint_stream", "pickbus.v1.JointStreamTarget", "sub",
                    (None, "", "continuously"), "clients", "rad, rad/s",
                    "Streamed position or velocity targets: latest wins, the arm brakes 100 ms after the last",
                    qos="control")
STOP = _row("stop", f"{_ROBOT}/stop", "pickbus.v1.StopCommand", "sub", (None, "", "any"), "clients", "-",
            "Decelerate smoothly and hold", qos="control")
GRIPPER_COMMAND = _row("gripper_command", f"{_ROBOT}/gripper_command", "pickbus.v1.GripperCommand", "sub",
                       (None, "", "any"), "clients", "m, m/s, N",
                       "The robot's raw Franka Hand command (move, grasp, stop, home); answered on command_result",
                       qos="control")
RECOVER = _row("recover", f"{_ROBOT}/recover", "pickbus.v1.RecoverCommand", "sub", (None, "", "any"), "clients", "-",
               "Clear a robot error (libfranka automatic error recovery); answered on command_result", qos="control")
LEASE = _row("lease", f"{_ROBOT}/lease", "pickbus.v1.LeaseRequest", "query", (None, "", "on request"), _ROBOT_SIDE,
             "-", "Acquire, release, take over or query the arm's exclusive lease", "pickbus.v1.LeaseReply")
LEASE_STATE = _row("lease_state", f"{_ROBOT}/lease_state", "pickbus.v1.LeaseState", "pub", (1.0, "bus", "and on change"),
                   _ROBOT_SIDE, "-", "Who holds the arm's lease, since when, takeovers", qos="control")
LEASE_HEARTBEAT = _row("lease_heartbeat", f"{_ROBOT}/lease_heartbeat", "pickbus.v1.LeaseHeartbeat", "pub",
                       (20.0, "wall", "while a lease that asked for it is held (PICKBUS_LEASE_HEARTBEAT_MS)"),
                       "the lease holder", "-", "The holder is still there: without it for 3 periods the arm brakes",
                       qos="control")
MATCH_START = _row("match_start", "pickbus/{cell}/match/start", "pickbus.v1.MatchStart", "pub",
                   (1.0, "bus", "from the start, latched"), "referee | operator", "ns, s",
                   "When the match started on the bus clock and how long it lasts (a real cell has no sim t = 0)")
STRATEGY_STATE = _row("strategy_state", "pickbus/{cell}/strategy/{arm}/state", "pickbus.v1.StrategyState", "pub",
                      (1.0, "bus", "and on change, latched"), "strategy", "m, -",
                      "A strategy's phase, stack model, calibration and counters, for a successor")
STRATEGY_TF = _row("strategy_tf", "pickbus/{cell}/strategy/{arm}/tf", "foxglove.FrameTransforms", "pub",
                   (None, "", "as the script sends them"), "course script", "m, quaternion",
                   "Frames a course script broadcasts (tf.TransformBroadcaster), shown in Foxglove")
STRATEGY_ROS = _row("strategy_ros", "pickbus/{cell}/strategy/{arm}/ros/{topic}", "pickbus.v1.RosMessage", "pub",
                    (None, "", "as the script publishes"), "course script", "-",
                    "A course script's own ROS topic (rospy.Publisher / Subscriber): /vis/trace is ros/vis/trace, "
                    "the message as JSON")
SIM_TRUTH = _row("sim_truth", "pickbus/{cell}/sim/truth", "pickbus.v1.SimTruth", "pub", (10.0, "sim", ""), "sim",
                 "m, quaternion", "Ground truth of every block: referee and tests only")
OVERVIEW_IMAGE = _row("overview_image", "pickbus/{cell}/sim/overview/image", "pickbus.v1.CameraImage", "pub",
                      (None, "", "at `pickbus sim --overview-rate` (off by default)"), "sim", "px",
                      "Fixed overview camera (sim only)", qos="bulk")
MID_IMAGE = _row("mid_image", "pickbus/{cell}/sim/mid/image", "pickbus.v1.CameraImage", "pub",
                 (10.0, "sim", "the world's mid_camera.rate_hz, with `pickbus sim --mid-camera`, only while "
                               "subscribed"), "sim", "px",
                 "Fixed middle camera 640x480 RGB8 (the course's get_mid_rgb) with intrinsics and T_world_camera",
                 qos="bulk")
MID_DEPTH = _row("mid_depth", "pickbus/{cell}/sim/mid/depth", "pickbus.v1.CameraImage", "pub",
                 (10.0, "sim", "as mid_image, the same stamps"), "sim", "m",
                 "Fixed middle camera depth, DEPTH_32FC1: m along the optical axis, NaN out of range (get_mid_depth)",
                 qos="bulk")
FK = _row("fk", "pickbus/{cell}/kinematics/fk", "pickbus.v1.FKRequest", "query", (None, "", "on request"),
          "kinematics", "m, rad", "Forward kinematics of all links and TCP", "pickbus.v1.FKResponse")
JACOBIAN = _row("jacobian", "pickbus/{cell}/kinematics/jacobian", "pickbus.v1.JacobianRequest", "query",
                (None, "", "on request"), "kinematics", "m/rad, 1", "Geometric Jacobian 6x7 at the TCP",
                "pickbus.v1.JacobianResponse")
IK = _row("ik", "pickbus/{cell}/kinematics/ik", "pickbus.v1.IKRequest", "query", (None, "", "on request"),
          "kinematics", "m, rad", "Inverse kinematics with a seed", "pickbus.v1.IKResponse")
PLAN = _row("plan", "pickbus/{cell}/kinematics/plan", "pickbus.v1.PlanRequest", "query", (None, "", "on request"),
            "kinematics", "rad, s", "Time-parameterised, limit-checked trajectory", "pickbus.v1.PlanResponse")
GRIPPER_ACTION = _row("gripper_action", "pickbus/{cell}/gripper/{arm}/command", "pickbus.v1.GripperCommand", "query",
                      (None, "", "on request"), "gripper", "m, m/s, N",
                      "The gripper service's blocking move / grasp / stop / homing; answers when the fingers stop",
                      "pickbus.v1.GripperResult")
GRIPPER_EVENTS = _row("gripper_events", "pickbus/{cell}/gripper/{arm}/events", "pickbus.v1.GripperEvent", "pub",
                      (None, "", "on change"), "gripper", "m", "Grasped, released, held object lost")
DETECTIONS = _row("detections", f"{_PERCEPTION}/detections", "pickbus.v1.BlockDetections", "pub",
                  (None, "", "per image"), "perception", "m, quaternion", "Blocks seen by an arm's camera")
DETECTION_DEMAND = _row("detection_demand", f"{_PERCEPTION}/demand", "pickbus.v1.DetectionDemand", "sub",
                        (None, "", "per look"), "perception", "frames, ns",
                        "A client's request for detections of the next frames (perception asks the camera)")
TURNTABLE = _row("turntable", f"{_PERCEPTION}/turntable", "pickbus.v1.TurntableTrack", "pub", (10.0, "bus", ""),
                 "perception", "rad/s, rad, m", "Turntable angular velocity, phase, centre, tracked blocks")
PREDICT = _row("predict", f"{_PERCEPTION}/predict", "pickbus.v1.PredictRequest", "query", (None, "", "on request"),
               "perception", "m, quaternion", "Pose of a turntable block at a future bus time",
               "pickbus.v1.PredictResponse")
DEBUG_IMAGE = _row("debug_image", f"{_PERCEPTION}/debug_image", "foxglove.CompressedImage", "pub", (5.0, "bus", ""),
                   "perception", "px", "Annotated camera image: tags, block axes, names", qos="bulk")
SCORE = _row("score", "pickbus/{cell}/referee/score", "pickbus.v1.MatchScore", "pub", (1.0, "bus", "and a final"),
             "referee", "points, mm", "Live score and final summary")
MATCH_EVENTS = _row("match_events", "pickbus/{cell}/referee/events", "pickbus.v1.MatchEvent", "pub",
                    (None, "", "on change"), "referee", "-", "Stacked, removed, toppled, final")
LOCKSTEP_RELEASE = _row("lockstep_release", "pickbus/{cell}/lockstep/release", "pickbus.v1.LockstepRelease", "pub",
                        (None, "", "per released tick (lockstep clock only)"), "sim", "ns",
                        "Lockstep time: sim time is now tick_ns; take what was sent before it, then run")
LOCKSTEP_DONE = _row("lockstep_done", "pickbus/{cell}/lockstep/done/{service}", "pickbus.v1.LockstepDone", "pub",
                     (None, "", "per released tick, and at a join"), "lockstep participants", "ns",
                     "Lockstep time: a participant is done with a tick (every thread waits); its wake-ups and queries")
LOCKSTEP_STATE = _row("lockstep_state", "pickbus/{cell}/lockstep/state", "pickbus.v1.LockstepState", "pub",
                      (1.0, "wall", "lockstep clock only"), "sim", "ns, s",
                      "Lockstep time: the barrier's participants and what each holds the clock for")
RECORDING_GAP = _row("recording_gap", "pickbus/{cell}/recorder/gap", "pickbus.v1.RecordingGap", "pub",
                     (None, "", "when a service's token vanishes, and when it returns"), "recorder", "ns, s",
                     "A service the recording lost sight of (a crash, a cut link) and when it came back")
SERVICE_STATUS = _row("service_status", "pickbus/{cell}/{service}/status", "pickbus.v1.ServiceStatus", "pub",
                      (1.0, "wall", "10 Hz in a service's first 3 s: a start-up probe waits 0.1 s, not 1"),
                      "every service", "-", "Health, phase and counters of a service")
ALIVE = _row("alive", "pickbus/{cell}/alive/{service}", "(liveliness token)", "token", (None, "", "-"),
             "every service", "-", "Present while the service runs; listed by `pickbus services`")

#: a service's status in its first STATUS_STARTUP_S wall s goes out every STATUS_STARTUP_PERIOD_S: whoever waits
#: for it to be RUNNING (a launcher's ``pickbus health`` probe, a test) waits 0.1 s, not up to the 1 s period
STATUS_STARTUP_S = 3.0
STATUS_STARTUP_PERIOD_S = 0.1


def status_period_s(uptime_s: float) -> float:
    """Wall s to the next ServiceStatus of a service up ``uptime_s`` wall s (the key table's period after start-up)."""
    return STATUS_STARTUP_PERIOD_S if uptime_s < STATUS_STARTUP_S else SERVICE_STATUS.period_s


KEYS: tuple[KeySpec, ...] = (
    CLOCK, JOINT_STATE, GRIPPER_STATE, CAMERA_IMAGE, CAMERA_DEMAND, MOTION_STATE, COMMAND_RESULT, ROBOT_STATUS, JOINT_TARGET,
    JOINT_TRAJECTORY, JOINT_STREAM, STOP, GRIPPER_COMMAND, RECOVER, LEASE, LEASE_STATE, LEASE_HEARTBEAT, MATCH_START, STRATEGY_STATE,
    STRATEGY_TF, STRATEGY_ROS, SIM_TRUTH, OVERVIEW_IMAGE, MID_IMAGE, MID_DEPTH, FK, JACOBIAN, IK, PLAN,
    GRIPPER_ACTION, GRIPPER_EVENTS, DETECTIONS, DETECTION_DEMAND, TURNTABLE, PREDICT, DEBUG_IMAGE, SCORE, MATCH_EVENTS,
    LOCKSTEP_RELEASE, LOCKSTEP_DONE, LOCKSTEP_STATE, RECORDING_GAP, SERVICE_STATUS, ALIVE,
)

_BY_NAME = {k.name: k for k in KEYS}


def spec(name: str) -> KeySpec:
    """The key table row called ``name``; KeyError lists the valid names."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no key named {name!r}; valid: {', '.join(_BY_NAME)}") from None


def from_bridge(row: KeySpec) -> bool:
    """True for a key the robot bridge publishes (the sim, under lockstep the coordinator)."""
    return row.kind == "pub" and "sim" in (p.strip() for p in row.producer.split("|"))


def key(row: KeySpec | str, cell: str, arm: str | None = None, service: str | None = None) -> str:
    """The concrete key expression of a row (or a row's name): :meth:`KeySpec.expr`."""
    return (spec(row) if isinstance(row, str) else row).expr(cell, arm, service)


def cell_keys(cell: str) -> str:
    """The key expression of everything in a cell: ``pickbus/<cell>/**`` (what the recorder records)."""
    return f"{ROOT}/{cell}/**"


class KeyParts(NamedTuple):
    """A concrete key read back: ``pickbus/<cell>/<service>/<topic>`` (``topic`` may have several
    chunks, or be empty as in ``pickbus/<cell>/clock``)."""

    cell: str
    service: str
    topic: str

    @property
    def rel(self) -> str:
        """The key relative to its cell: ``robot/red/joint_state``."""
        return f"{self.service}/{self.topic}" if self.topic else self.service

    @property
    def arm(self) -> str:
        """The arm chunk after the service (``robot/<arm>/...``), or ``""`` if there is none."""
        first = self.topic.split("/", 1)[0]
        return first if first in ARMS else ""


def split_key(key: str) -> KeyParts | None:
    """The parts of a pickbus key, or None for a key outside ``pickbus/<cell>/<service>...``."""
    parts = key.split("/", 3)
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    return KeyParts(parts[1], parts[2], parts[3] if len(parts) > 3 else "")


def in_cell(key: str, cell: str) -> str:
    """The same key in another cell (a key outside the pickbus tree is returned unchanged)."""
    p = split_key(key)
    return key if p is None else f"{ROOT}/{cell}/{p.rel}"


def _cell(text: str) -> str:
    """Markdown table cell text: ``|`` escaped so it does not split the cell."""
    return text.replace("|", "\\|")


def markdown_table() -> str:
    """The key table as Markdown (docs/reference/keys.md embeds it, written by ``pickbus docs``)."""
    rows = ["| key | type | dir | rate | qos | producer | units | what |", "|---|---|---|---|---|---|---|---|"]
    for k in KEYS:
        t = (k.template.replace("{cell}", "<cell>").replace("{arm}", "<arm>").replace("{service}", "<service>")
             .replace("{topic}", "<topic>"))
        cells = (f"`{t}`", f"`{k.type_text}`", k.kind, k.rate_text, k.qos, k.producer, k.units, k.description)
        rows.append("| " + " | ".join(_cell(c) for c in cells) + " |")
    return "\n".join(rows)
