"""``pickbus router``: the embedded Zenoh router (router mode, multicast scouting off)."""

from __future__ import annotations

import argparse
import logging
import os
import signal
import threading

from pickbus.bus.config import DEFAULT_CELL, DEFAULT_ROUTER
from pickbus import environment
from pickbus.bus.router import Router
from pickbus.bus.wiring import Wiring
from pickbus.log import kv, setup_logging
from pickbus.service import watch_launcher

HELP = "Run the embedded Zenoh router that every pickbus process connects to."

#: the router carries every key and reads or writes none itself (``pickbus graph``)
WIRING = Wiring()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--listen", default=os.environ.get("PICKBUS_LISTEN", DEFAULT_ROUTER),
                        help="endpoint(s) to listen on, comma-separated (env PICKBUS_LISTEN, default %(default)s)")
    parser.add_argument("--peers", default=os.environ.get("PICKBUS_ROUTER_PEERS", ""),
                        help="other routers to connect to, comma-separated: a cell across hosts, one router each "
                             "(env PICKBUS_ROUTER_PEERS, default none)")
    parser.add_argument("--cell", default=os.environ.get("PICKBUS_CELL", DEFAULT_CELL),
                        help="cell its liveliness token and status are in (env PICKBUS_CELL, default %(default)s)")
    parser.add_argument("--name", default=os.environ.get("PICKBUS_NAME") or "router",
                        help="its service name: liveliness token and status key (env PICKBUS_NAME, default router)")
    parser.add_argument("--log-level", default=None)
    parser.add_argument("--log-format", default=None, choices=("json", "text"))


def run(args: argparse.Namespace) -> int:
    setup_logging(args.name, args.log_level, args.log_format)
    log = logging.getLogger("pickbus.router")
    environment.check()   # a PICKBUS_* name pickbus does not read (a typo): refused at once
    endpoints = tuple(e for e in args.listen.split(",") if e)
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    watch_launcher(stop.set)  # a launcher killed outright takes its router with it
    peers = tuple(e for e in args.peers.split(",") if e)
    with Router(endpoints, cell=args.cell, peers=peers, name=args.name) as router:
        # secure: user/password + mutual TLS (tcp/ endpoints served as tls/) + the ACL (PICKBUS_SECRETS)
        log.info("router listening", extra=kv(endpoints=list(router.listening), peers=list(peers), cell=args.cell,
                                              secure=router.secure, acl=router.acl))
        stop.wait()
    log.info("router stopped")
    return 0
