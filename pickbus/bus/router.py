"""The embedded router: eclipse-zenoh in router mode, the single-machine default.

``pickbus router`` runs it as a process; :class:`Router` runs it in-process (tests, benchmarks).
Like every service it declares a liveliness token ``pickbus/<cell>/alive/router`` and publishes a
RUNNING ``ServiceStatus`` once a wall second on ``pickbus/<cell>/router/status``, so ``pickbus
services`` lists it and ``pickbus health router`` probes it like the others.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time

import zenoh

from pickbus import __version__
from pickbus.bus import keys
from pickbus.bus.codec import encoding_for
from pickbus.bus.config import DEFAULT_CELL, BusConfig
from pickbus.errors import BusError
from pickbus.v1 import common_pb2

__all__ = ["Router"]

NAME = "router"


class Router:
    """An in-process Zenoh router listening on ``endpoints`` (context manager), alive in ``cell``.

    ``peers``: other routers to connect to (``PICKBUS_ROUTER_PEERS``: a cell across hosts, one router
    each); Zenoh routes between them and retries a lost or not yet started peer forever. ``name``: its
    service name (token, status key); give each router of a cell its own (``router-robot``, ...).
    """

    def __init__(self, endpoints: tuple[str, ...], cell: str = DEFAULT_CELL,
                 peers: tuple[str, ...] = (), name: str = NAME) -> None:
        # with PICKBUS_SECRETS: the user dictionary, the ACL and the router's certificate (mutual TLS)
        cfg = BusConfig(cell=cell, mode="router", listen=endpoints, connect=endpoints,
                        peers=peers).for_identity(NAME)
        self.secure = cfg.secure
        self.acl = bool(cfg.acl_file)
        #: the endpoints as served (``tls/`` when mutual TLS is configured)
        self.listening = tuple(json.loads(cfg.zenoh_json())["listen"]["endpoints"])
        self.peers = peers
        self.name = name
        self.endpoints = endpoints
        self.cell = cfg.cell
        self._started = time.monotonic()
        try:
            self._session = zenoh.open(zenoh.Config.from_json5(cfg.zenoh_json()))
        except Exception as exc:
            raise BusError(f"cannot start the router on {', '.join(endpoints)}: {exc}") from exc
        self._token = self._session.liveliness().declare_token(keys.ALIVE.expr(self.cell, service=name))
        self._status = self._session.declare_publisher(keys.SERVICE_STATUS.expr(self.cell, service=name),
                                                       encoding=encoding_for(common_pb2.ServiceStatus))
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._status_loop, name="router-status", daemon=True)
        self._thread.start()

    def _status_loop(self) -> None:
        seq = 0
        while not self._stop.wait(keys.status_period_s(time.monotonic() - self._started)):
            seq += 1
            msg = common_pb2.ServiceStatus(service=self.name, state=common_pb2.ServiceStatus.RUNNING, phase="routing",
                                           version=__version__, uptime_s=time.monotonic() - self._started,
                                           host=socket.gethostname(), pid=os.getpid())
            msg.header.seq = seq
            msg.header.stamp_ns = msg.header.wall_ns = time.time_ns()
            try:
                self._status.put(msg.SerializeToString())
            except Exception:  # a closing session
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self._token.undeclare()
        self._session.close()

    def __enter__(self) -> "Router":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
