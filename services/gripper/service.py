"""``pickbus gripper``: the gripper service for one or more arms (see :mod:`services.gripper`)."""

from __future__ import annotations

import argparse
import dataclasses

from pickbus.bus.deps import ROBOT
from pickbus.service import ServiceRuntime
from pickbus.settings import ServiceSettings, arms_setting, setting
from services.gripper.hand import GripperService

HELP = "Run the gripper service: blocking Franka Hand operations and held-object events."


@dataclasses.dataclass(frozen=True)
class GripperSettings(ServiceSettings):
    """arms: the arms served. timeout: an operation's timeout, bus s."""

    arms: tuple[str, ...] = arms_setting("arms to serve, comma-separated")
    timeout: float = setting(5.0, "operation timeout, bus seconds", low=0.0)


#: the settings this verb reads (``pickbus config``)
SETTINGS = GripperSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    GripperSettings.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    cfg = GripperSettings.from_args(args)
    with ServiceRuntime("gripper", cfg, needs=[ROBOT]) as rt:
        services = [GripperService(rt.node, a, cfg.timeout) for a in cfg.arms]
        rt.log.info("serving", extra={"fields": {"arms": [s.arm for s in services]}})
        rt.wait()
    return 0
