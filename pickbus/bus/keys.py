"""The key table: the contract between pickbus services (key, type, rate, units, direction).

Every key is ``pickbus/<cell>/<service>/<topic>``. ``<service>`` is the role that owns the key
(``robot`` is whatever bridge speaks for the arms: the sim or a real gateway), ``<topic>`` may have
several chunks (``blue/joint_state``). Liveliness tokens are ``pickbus/<cell>/alive/<instance>``.
The README's key table is generated from :data:`KEYS` (``pickbus keys --markdown``), and a test
checks the two agree.
"""

from __future__ import annotations

from typing import NamedTuple

__all__ = ["KeySpec", "KEYS", "key", "robot_key", "alive_key", "spec", "ARMS", "ROOT"]

ROOT = "pickbus"
ARMS = ("red", "blue")


class KeySpec(NamedTuple):
    """One row of the key table. ``template`` uses ``{cell}`` and ``{arm}`` placeholders."""

    name: str
    template: str
    msg_type: str      # full protobuf type name
    kind: str          # pub | sub | query
    rate: str          # nominal rate, e.g. "500 Hz (sim time)"; "on request" for queryables
    producer: str      # who publishes (or answers)
    units: str
    description: str


KEYS: tuple[KeySpec, ...] = (
    KeySpec("clock", "pickbus/{cell}/clock", "pickbus.v1.Clock", "pub", "every 2nd step (250 Hz sim)", "sim",
            "ns", "Sim time; every service's bus clock follows it when present"),
    KeySpec("joint_state", "pickbus/{cell}/robot/{arm}/joint_state", "pickbus.v1.JointState", "pub",
            ">= 500 Hz (sim time)", "sim | gateway", "rad, rad/s, N m",
            "Measured joint positions, velocities, external torques, tracked reference"),
    KeySpec("gripper_state", "pickbus/{cell}/robot/{arm}/gripper_state", "pickbus.v1.GripperState",
            "pub", "50 Hz", "sim | gateway", "m, m/s, N", "Finger width, grasp state"),
    KeySpec("camera_image", "pickbus/{cell}/robot/{arm}/camera/image", "pickbus.v1.CameraImage", "pub",
            "30 Hz (sim time)", "sim | gateway", "px", "Eye-in-hand image 800x448 with intrinsics"),
    KeySpec("motion_state", "pickbus/{cell}/robot/{arm}/motion_state", "pickbus.v1.MotionState", "pub",
            "50 Hz", "sim | gateway", "rad, s", "Progress and arrival of the executing motion"),
    KeySpec("command_result", "pickbus/{cell}/robot/{arm}/command_result", "pickbus.v1.CommandResult",
            "pub", "per command", "sim | gateway", "-", "Accepted or refused (code + text)"),
    KeySpec("robot_status", "pickbus/{cell}/robot/{arm}/status", "pickbus.v1.ServiceStatus", "pub",
            "1 Hz", "sim | gateway", "-", "Phase and counters: received, refused, decode errors, drops"),
    KeySpec("joint_target", "pickbus/{cell}/robot/{arm}/joint_target", "pickbus.v1.JointTarget", "sub",
            "any", "clients", "rad", "Go to a configuration (time-optimal, jerk-limited)"),
    KeySpec("joint_trajectory", "pickbus/{cell}/robot/{arm}/joint_trajectory",
            "pickbus.v1.JointTrajectory", "sub", "any", "clients", "rad, s",
            "Follow a time-parameterised trajectory (preempts the running one)"),
    KeySpec("stop", "pickbus/{cell}/robot/{arm}/stop", "pickbus.v1.StopCommand", "sub", "any",
            "clients", "-", "Decelerate smoothly and hold"),
    KeySpec("gripper_command", "pickbus/{cell}/robot/{arm}/gripper_command",
            "pickbus.v1.GripperCommand", "sub", "any", "clients", "m, m/s, N",
            "Move, grasp, stop or home the Franka Hand"),
    KeySpec("sim_truth", "pickbus/{cell}/sim/truth", "pickbus.v1.SimTruth", "pub", "10 Hz (sim)", "sim",
            "m, quaternion", "Ground truth of every block: referee and tests only"),
    KeySpec("overview_image", "pickbus/{cell}/sim/overview/image", "pickbus.v1.CameraImage", "pub",
            "on request", "sim", "px", "Fixed overview camera (sim only)"),
    KeySpec("fk", "pickbus/{cell}/kinematics/fk", "pickbus.v1.FKRequest -> pickbus.v1.FKResponse",
            "query", "on request", "kinematics", "m, rad", "Forward kinematics of all links and TCP"),
    KeySpec("jacobian", "pickbus/{cell}/kinematics/jacobian",
            "pickbus.v1.JacobianRequest -> pickbus.v1.JacobianResponse", "query", "on request",
            "kinematics", "m/rad, 1", "Geometric Jacobian 6x7 at the TCP"),
    KeySpec("ik", "pickbus/{cell}/kinematics/ik", "pickbus.v1.IKRequest -> pickbus.v1.IKResponse",
            "query", "on request", "kinematics", "m, rad", "Inverse kinematics with a seed"),
    KeySpec("plan", "pickbus/{cell}/kinematics/plan", "pickbus.v1.PlanRequest -> pickbus.v1.PlanResponse",
            "query", "on request", "kinematics", "rad, s", "Time-parameterised, limit-checked trajectory"),
    KeySpec("gripper_cmd", "pickbus/{cell}/gripper/{arm}/command",
            "pickbus.v1.GripperCommand -> pickbus.v1.GripperResult", "query", "on request", "gripper", "m, m/s, N",
            "Blocking move / grasp / stop / homing; answers when the fingers stop"),
    KeySpec("gripper_events", "pickbus/{cell}/gripper/{arm}/events", "pickbus.v1.GripperEvent", "pub",
            "on change", "gripper", "m", "Grasped, released, held object lost"),
    KeySpec("detections", "pickbus/{cell}/perception/{arm}/detections", "pickbus.v1.BlockDetections",
            "pub", "per image", "perception", "m, quaternion", "Blocks seen by an arm's camera"),
    KeySpec("turntable", "pickbus/{cell}/perception/{arm}/turntable", "pickbus.v1.TurntableTrack", "pub",
            "10 Hz (bus time)", "perception", "rad/s, rad, m", "Turntable angular velocity, phase, centre, tracked blocks"),
    KeySpec("predict", "pickbus/{cell}/perception/{arm}/predict",
            "pickbus.v1.PredictRequest -> pickbus.v1.PredictResponse", "query", "on request", "perception",
            "m, quaternion", "Pose of a turntable block at a future bus time"),
    KeySpec("debug_image", "pickbus/{cell}/perception/{arm}/debug_image", "foxglove.CompressedImage", "pub",
            "5 Hz (bus time)", "perception", "px", "Annotated camera image: tags, block axes, names"),
    KeySpec("score", "pickbus/{cell}/referee/score", "pickbus.v1.MatchScore", "pub", "1 Hz + final",
            "referee", "points, mm", "Live score and final summary"),
    KeySpec("match_events", "pickbus/{cell}/referee/events", "pickbus.v1.MatchEvent", "pub", "on change",
            "referee", "-", "Stacked, removed, toppled, final"),
    KeySpec("service_status", "pickbus/{cell}/{service}/status", "pickbus.v1.ServiceStatus", "pub",
            "1 Hz", "every service", "-", "Health, phase and counters of a service"),
    KeySpec("alive", "pickbus/{cell}/alive/{service}", "(liveliness token)", "token", "-",
            "every service", "-", "Present while the service runs; listed by `pickbus services`"),
)

_BY_NAME = {k.name: k for k in KEYS}


def spec(name: str) -> KeySpec:
    """The key table row called ``name``; KeyError lists the valid names."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"no key named {name!r}; valid: {', '.join(_BY_NAME)}") from None


def key(name: str, cell: str, arm: str | None = None, service: str | None = None) -> str:
    """The concrete key expression for table row ``name``."""
    s = spec(name)
    if "{arm}" in s.template and arm not in ARMS:
        raise KeyError(f"key {name!r} needs an arm, one of {', '.join(ARMS)}; got {arm!r}")
    return s.template.format(cell=cell, arm=arm or "", service=service or "")


def robot_key(cell: str, arm: str, topic: str) -> str:
    """``pickbus/<cell>/robot/<arm>/<topic>``."""
    return f"{ROOT}/{cell}/robot/{arm}/{topic}"


def alive_key(cell: str, service: str) -> str:
    """Liveliness token key of a service instance."""
    return f"{ROOT}/{cell}/alive/{service}"


def markdown_table() -> str:
    """The key table as Markdown (the README embeds it)."""
    rows = ["| key | type | dir | rate | producer | units | what |", "|---|---|---|---|---|---|---|"]
    for k in KEYS:
        t = k.template.replace("{cell}", "<cell>").replace("{arm}", "<arm>").replace("{service}", "<service>")
        rows.append(f"| `{t}` | `{k.msg_type}` | {k.kind} | {k.rate} | {k.producer} | {k.units} | {k.description} |")
    return "\n".join(rows)
