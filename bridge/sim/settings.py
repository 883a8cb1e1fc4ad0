"""The sim bridge's settings (``pickbus sim --help``; ``pickbus config sim`` shows the effective ones).

Units: rates in Hz of sim time, durations in sim s unless named wall s; ``speed`` 0 means as fast as
the machine goes (``max``). ``{arm}`` in ``lockstep_participants``, ``wait_for`` and ``lease``
stands for each simulated arm.
"""

from __future__ import annotations

import argparse
import dataclasses

from bridge.sim.demand import DEMAND_MODES
from bridge.sim.lockstep import GRACE_S, HEARTBEAT_S
from bridge.sim.pacing import PACE_MODES
from pickbus.bus.lockstep import CLOCK_MODES
from pickbus.settings import ServiceSettings, arms_setting, setting, world_setting
from pickbus.world.config import REALISM_LEVELS

__all__ = ["SimSettings", "parse_speed", "parse_rate"]


def parse_speed(text: str) -> float:
    """``max`` (or 0, inf) -> 0.0, as fast as possible; else a factor > 0 of real time."""
    if text in ("max", "0", "inf"):
        return 0.0
    v = float(text)
    if not v > 0:
        raise argparse.ArgumentTypeError("speed must be > 0 or 'max'")
    return v


def parse_rate(text: str) -> float:
    """A frame rate: Hz > 0, finite."""
    v = float(text)
    if not 0 < v < float("inf"):
        raise argparse.ArgumentTypeError(f"rate must be a positive number of Hz, got {text!r}")
    return v


@dataclasses.dataclass(frozen=True)
class SimSettings(ServiceSettings):
    """The world, its pacing and clock, what the sim renders and publishes, and who it waits for."""

    teams: tuple[str, ...] = arms_setting("arms to simulate: blue, red or red,blue")
    seed: int = setting(0, "world seed", env="PICKBUS_SEED")
    speed: float = setting(1.0, "pacing: 1 = real time, 4 = 4x, max = as fast as possible", env="PICKBUS_SPEED",
                           parse=parse_speed)
    pace: str = setting("none", "perception: hold sim time before a camera frame until the previous one's "
                        "detections are out (realtime clock only)", env="PICKBUS_PACE", choices=PACE_MODES)
    pace_timeout: float = setting(0.25, "wall s to wait per frame when pacing", low=0.0)
    clock: str = setting("realtime", "lockstep: sim time advances only when every participant is done with the "
                         "present (a match is a function of its seed; --speed and --pace do not apply); realtime: "
                         "--speed/--pace pacing", env="PICKBUS_CLOCK", choices=CLOCK_MODES, parse=str.lower)
    lockstep_participants: str = setting("", "comma-separated services the lockstep barrier waits for, {arm} "
                                         "standing for each arm", env="PICKBUS_LOCKSTEP_PARTICIPANTS")
    lockstep_grace: float = setting(GRACE_S, "wall s a silent participant holds the clock before it is dropped "
                                    "from the barrier", env="PICKBUS_LOCKSTEP_GRACE", low=0.0)
    lockstep_heartbeat: float = setting(HEARTBEAT_S, "sim s between barrier steps when no participant asks for "
                                        "one sooner", env="PICKBUS_LOCKSTEP_HEARTBEAT", low=1e-3)
    world: str | None = world_setting()
    perturb: bool = setting(False, "apply the hidden calibration perturbations")
    realism: str = setting("off", "sim-to-real effects (camera noise, blur, light, distortion, JPEG, latency, "
                           "drops; robot reading noise; block friction and mass, turntable drift), hidden from the "
                           "services like --perturb", env="PICKBUS_REALISM", choices=REALISM_LEVELS)
    camera: bool = setting(True, "do not render arm cameras", flag="--no-camera")
    camera_rate: float | None = setting(None, "camera rate, Hz sim time (none or 0: the world config's)", low=0.0)
    camera_encoding: str = setting("rgb8", "the arm cameras' images: raw rgb8 (one host), or jpeg (a stream that "
                                   "fits a slow link between hosts: about 1/60 of the bytes at quality 80) or png",
                                   env="PICKBUS_CAMERA_ENCODING", choices=("rgb8", "jpeg", "png"))
    jpeg_quality: int = setting(80, "JPEG quality of --camera-encoding jpeg", env="PICKBUS_JPEG_QUALITY",
                                low=1, high=100)
    camera_demand: str = setting("auto", "on: render an arm camera only while a consumer demands frames "
                                 "(camera_demand key); off: whenever anyone subscribes; auto: on under lockstep time",
                                 env="PICKBUS_CAMERA_DEMAND", choices=DEMAND_MODES)
    overview_rate: float = setting(0.0, "overview camera rate, Hz (0 = off)", low=0.0)
    mid_camera: bool = setting(False, "publish the fixed middle camera (RGB on sim/mid/image, depth on "
                               "sim/mid/depth), each rendered only while someone subscribes", env="PICKBUS_MID_CAMERA")
    mid_rate: float | None = setting(None, "middle camera rate, Hz sim time (implies --mid-camera; default: the "
                                     "world's mid_camera.rate_hz)", parse=parse_rate)
    state_decimation: int = setting(1, "publish joint state every N physics steps (1: every step, 500 Hz; "
                                    "pickbus match under lockstep uses 5, 100 Hz)", env="PICKBUS_STATE_DECIMATION",
                                    low=1)
    timestep: float | None = setting(None, "physics step, s (default: world config)", low=1e-5, high=0.01)
    duration: float = setting(0.0, "stop after this many sim seconds (0 = run)", env="PICKBUS_SIM_DURATION",
                              low=0.0)
    wait_for: str = setting("", "comma-separated services whose liveliness tokens must be present before sim time "
                            "starts, {arm} standing for each simulated arm, e.g. 'referee,strategy-{arm}'",
                            env="PICKBUS_WAIT_FOR")
    wait_timeout: float = setting(180.0, "wall seconds to wait for them", low=0.0)
    match_duration: float = setting(0.0, "the match length, sim s: the command digest (the determinism hash) counts "
                                    "the commands taken up to it (0 = all)", env="PICKBUS_DURATION", low=0.0)
    command_log: str = setting("", "write a line per command taken (sim ns, arm, type, hash) to this file, to find "
                               "where two runs part", env="PICKBUS_COMMAND_LOG")
    lease: str = setting("", "service holding each arm's lease, with {arm} for the arm (e.g. 'strategy-{arm}'): "
                         "when its liveliness token vanishes the arm stops smoothly", env="PICKBUS_LEASE")
