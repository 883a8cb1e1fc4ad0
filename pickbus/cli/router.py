"""``pickbus router``: the embedded Zenoh router (router mode, multicast scouting off)."""

from __future__ import annotations

import argparse
import dataclasses
import logging
import signal
import threading

from pickbus.bus.config import DEFAULT_CELL, DEFAULT_ROUTER
from pickbus.bus.router import Router
from pickbus.bus.wiring import Wiring
from pickbus.log import kv, setup_logging
from pickbus.service import watch_launcher
from pickbus.settings import ServiceSettings, setting

HELP = "Run the embedded Zenoh router that every pickbus process connects to."

#: the router carries every key and reads or writes none itself (``pickbus graph``)
WIRING = Wiring()


@dataclasses.dataclass(frozen=True)
class RouterSettings(ServiceSettings):
    """listen: the endpoints it listens on; peers: the other routers of a cell spread over hosts."""

    OMIT = ("router", "needs")   # it is the router, and needs no one

    listen: tuple[str, ...] = setting((DEFAULT_ROUTER,), "endpoint(s) to listen on, comma-separated",
                                      env="PICKBUS_LISTEN")
    peers: tuple[str, ...] = setting((), "other routers to connect to, comma-separated: a cell across hosts, one "
                                     "router each (default none)", env="PICKBUS_ROUTER_PEERS")


#: the settings this verb reads (``pickbus config``)
SETTINGS = RouterSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    RouterSettings.add_arguments(parser)


def run(ns: argparse.Namespace) -> int:
    args = RouterSettings.from_args(ns)   # a PICKBUS_* name pickbus does not read (a typo): refused at once
    name, cell = args.name or "router", args.cell or DEFAULT_CELL
    setup_logging(name, args.log_level, args.log_format)
    log = logging.getLogger("pickbus.router")
    endpoints = args.listen
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    watch_launcher(stop.set, args.launcher_pid)  # a launcher killed outright takes its router with it
    peers = args.peers
    with Router(endpoints, cell=cell, peers=peers, name=name) as router:
        # secure: user/password + mutual TLS (tcp/ endpoints served as tls/) + the ACL (PICKBUS_SECRETS)
        log.info("router listening", extra=kv(endpoints=list(router.listening), peers=list(peers), cell=cell,
                                              secure=router.secure, acl=router.acl))
        stop.wait()
    log.info("router stopped")
    return 0
