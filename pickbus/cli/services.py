"""``pickbus services``: the live services of a cell, from their liveliness tokens."""

from __future__ import annotations

import argparse
import json

from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node

HELP = "List the services alive in a cell (their liveliness tokens)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--cell", default=None)
    parser.add_argument("--router", default=None)
    parser.add_argument("--timeout", type=float, default=1.0)


def run(args: argparse.Namespace) -> int:
    cfg = BusConfig.from_env(cell=args.cell, connect=args.router)
    with Node("cli-services", cfg, clock=False, liveliness=False) as node:
        names = node.live_services(args.timeout)
    if args.json:
        print(json.dumps({"cell": cfg.cell, "services": names}))
    else:
        for n in names:
            print(n)
    return 0
