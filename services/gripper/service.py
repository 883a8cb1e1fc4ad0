"""``pickbus gripper``: the gripper service for one or more arms (see :mod:`services.gripper`)."""

from __future__ import annotations

import argparse
import os

from pickbus.bus.deps import ROBOT
from pickbus.service import ServiceRuntime, add_bus_args
from services.gripper.hand import GripperService

HELP = "Run the gripper service: blocking Franka Hand operations and held-object events."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--arms", default=os.environ.get("PICKBUS_TEAMS", "blue"),
                        help="arms to serve, comma-separated (env PICKBUS_TEAMS, default %(default)s)")
    parser.add_argument("--timeout", type=float, default=5.0, help="operation timeout, bus seconds")
    add_bus_args(parser)


def run(args: argparse.Namespace) -> int:
    with ServiceRuntime("gripper", args, needs=[ROBOT]) as rt:
        services = [GripperService(rt.node, a.strip(), args.timeout) for a in args.arms.split(",") if a.strip()]
        rt.log.info("serving", extra={"fields": {"arms": [s.arm for s in services]}})
        rt.wait()
    return 0
