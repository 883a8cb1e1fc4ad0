"""The libfranka gateway's settings (``pickbus gateway --help``; ``pickbus config gateway`` shows them).

These are the process's settings; the robot's (address, model, control mode, limits) are a
:class:`bridge.real.config.GatewayConfig`, read from ``--config`` with the options here overriding
it. None means "what the config file says, else its default".
"""

from __future__ import annotations

import dataclasses

from bridge.real.config import CONTROL_MODES, MODELS
from pickbus.bus.keys import ARMS
from pickbus.settings import ServiceSettings, parse_list, setting

__all__ = ["GatewaySettings", "CONTROL"]

#: where the 1 kHz loop runs
CONTROL = ("process", "thread")


def _first_arm(text: str) -> str:
    """``PICKBUS_TEAMS``' first arm: the one this robot is."""
    arms = parse_list(text)
    return arms[0] if arms else ""


@dataclasses.dataclass(frozen=True)
class GatewaySettings(ServiceSettings):
    """The gateway's config file and its overrides, the arm it is, its lease and its control loop."""

    config: str | None = setting(None, "gateway YAML (robot_ip, model, control_mode, realtime_ignore, gripper, "
                                 "limit_scale, limits, rt_priority, external_torque); the options below override it",
                                 env="PICKBUS_GATEWAY_CONFIG")
    robot_ip: str | None = setting(None, "the robot's address", env="PICKBUS_ROBOT_IP")
    model: str | None = setting(None, "robot model: joint names and limits (default panda)", env="PICKBUS_ROBOT_MODEL",
                                choices=MODELS)
    control_mode: str | None = setting(None, "libfranka control mode (default joint_impedance)", choices=CONTROL_MODES)
    realtime_ignore: bool | None = setting(None, "libfranka RealtimeConfig.kIgnore: for kernels without real-time "
                                           "scheduling", const=True)
    gripper: bool | None = setting(None, "the robot has no Franka Hand", flag="--no-gripper", const=False)
    external_torque: bool | None = setting(None, "the robot's tau_ext_hat_filtered is no external torque estimate "
                                           "(franky-sim reports the measured joint torques there): no effort_ext, "
                                           "contact guards by lag only", flag="--no-external-torque", const=False)
    arm: str = setting("blue", "which arm of the cell this robot is (the first of PICKBUS_TEAMS)", env="PICKBUS_TEAMS",
                       parse=_first_arm, choices=ARMS)
    lease: str = setting("", "service holding the arm's lease, {arm} for the arm: the arm brakes when it vanishes",
                         env="PICKBUS_LEASE")
    world: str | None = setting(None, "world config YAML (the Panda's limits)", env="PICKBUS_WORLD")
    rt_priority: int | None = setting(None, "SCHED_FIFO priority of the control loop, 1-99 (the bus side gets half; "
                                      "0 = default scheduling; falls back to nice or the default where not "
                                      "permitted; default 80)", env="PICKBUS_GATEWAY_RT_PRIORITY", low=0, high=99)
    control: str = setting("process", "where the 1 kHz loop runs: its own process (no GIL shared with the bus side) "
                           "or a thread of the gateway", env="PICKBUS_GATEWAY_CONTROL", choices=CONTROL)
