"""The link between the two hosts' routers, through Toxiproxy: named link presets and cuts.

A two-host cell (``compose.two-host.yaml``) meshes router A (robot host) and router B (compute
host) with ``PICKBUS_ROUTER_PEERS`` / ``PICKBUS_PEER``, each naming the other. :class:`RouterLink`
puts one Toxiproxy proxy in each direction: ``to_robot`` (listen port -> A) is the peer B's router
connects to (:attr:`RouterLink.compute_peer`), ``to_compute`` (-> B) the one A's router connects to
(:attr:`RouterLink.robot_peer`); whichever connection Zenoh keeps between the two routers, it goes
through Toxiproxy. The services keep talking to their own host's router directly: only the
router-to-router link is shaped.

:data:`PRESETS` (the issue's links; every toxic on both streams, so a latency is paid each way):

- ``clean``: no toxic;
- ``lan``: 1 ms latency, 1 Gbit/s;
- ``wifi``: 10 ms +- 5 ms jitter, 50 Mbit/s.

:meth:`RouterLink.cut` cuts the link (``disable``: both proxies disabled, their connections closed
and new ones refused; ``timeout``: a ``timeout`` toxic with timeout 0, every byte held back while
the connections stay open), :meth:`RouterLink.restore` brings it back with the preset it had.

Inputs: the two routers' ``tcp/127.0.0.1:<port>`` endpoints, a :class:`ToxiproxyServer`.
Outputs: the peer endpoints to give the routers; the toxics, logged by the Toxiproxy client.
:func:`deployment_router_env` is the link settings the two-host deployment gives its routers (its
compose file's, e.g. the transport lease), for a rig that starts routers of its own;
:func:`deployment_heartbeat_ms` the lease heartbeat its strategy holds the arm with.
"""

from __future__ import annotations

import sys
from typing import Literal, Mapping, NamedTuple

from pickbus.launch.graph import find_compose, load_graph
from pickbus.testing.procs import Proc, start_proc
from pickbus.testing.toxiproxy import Proxy, Stream, ToxiproxyServer

__all__ = ["Toxic", "PRESETS", "CutMode", "RouterLink", "host_port", "kbytes_per_s", "deployment_router_env",
           "deployment_heartbeat_ms", "start_routers", "TWO_HOST_COMPOSE"]

TWO_HOST_COMPOSE = "compose.two-host.yaml"
#: the variables of the deployment's router that shape its link (not its names or endpoints)
LINK_VARIABLES = ("PICKBUS_LINK_LEASE_MS", "PICKBUS_SHARED_MEMORY")


def _deployment_env(service: str) -> dict[str, str]:
    graph = load_graph(find_compose(TWO_HOST_COMPOSE), {"PICKBUS_HOST": "robot", "PICKBUS_PEER": "tcp/127.0.0.1:1"})
    return dict(graph[service].environment)


def deployment_router_env() -> dict[str, str]:
    """The link settings (:data:`LINK_VARIABLES`) ``compose.two-host.yaml`` gives its routers."""
    env = _deployment_env("router")
    return {k: env[k] for k in LINK_VARIABLES if k in env}


def deployment_heartbeat_ms() -> int:
    """The lease heartbeat (ms) of ``compose.two-host.yaml``'s strategy (0: none)."""
    return int(_deployment_env("strategy-blue").get("PICKBUS_LEASE_HEARTBEAT_MS", "0") or 0)

CutMode = Literal["disable", "timeout"]


def kbytes_per_s(mbit_per_s: float) -> int:
    """A link's rate in Mbit/s as Toxiproxy's ``bandwidth`` toxic wants it (KB/s, 1 KB = 1000 B)."""
    return int(mbit_per_s * 1e6 / 8 / 1000)


class Toxic(NamedTuple):
    """One toxic of a preset, applied to both streams of both proxies."""

    kind: str
    attributes: dict[str, int]


#: the issue's named links
PRESETS: dict[str, tuple[Toxic, ...]] = {
    "clean": (),
    "lan": (Toxic("latency", {"latency": 1, "jitter": 0}), Toxic("bandwidth", {"rate": kbytes_per_s(1000.0)})),
    "wifi": (Toxic("latency", {"latency": 10, "jitter": 5}), Toxic("bandwidth", {"rate": kbytes_per_s(50.0)})),
}
STREAMS: tuple[Stream, ...] = ("upstream", "downstream")
CUT_TOXIC = "cut"


def host_port(endpoint: str) -> str:
    """``tcp/127.0.0.1:7447`` -> ``127.0.0.1:7447``."""
    return endpoint.split("/", 1)[1] if "/" in endpoint else endpoint


class RouterLink:
    """Two Toxiproxy proxies between router A (``robot``) and router B (``compute``) endpoints."""

    def __init__(self, server: ToxiproxyServer, robot: str, compute: str, preset: str = "clean") -> None:
        self.server = server
        self.to_robot: Proxy = server.proxy("to_robot", host_port(robot))
        self.to_compute: Proxy = server.proxy("to_compute", host_port(compute))
        self.preset = "clean"
        self.cut_mode: CutMode | None = None
        self.apply(preset)

    @property
    def compute_peer(self) -> str:
        """The endpoint router B connects to (the proxy to A): B's ``PICKBUS_PEER``."""
        return f"tcp/{self.to_robot.listen}"

    @property
    def robot_peer(self) -> str:
        """The endpoint router A connects to (the proxy to B): A's ``PICKBUS_PEER``."""
        return f"tcp/{self.to_compute.listen}"

    @property
    def proxies(self) -> tuple[Proxy, Proxy]:
        return self.to_robot, self.to_compute

    def apply(self, preset: str) -> None:
        """Replace the link's toxics by ``preset``'s (a :data:`PRESETS` name)."""
        toxics = PRESETS[preset]
        for p in self.proxies:
            p.clear()
            for t in toxics:
                for stream in STREAMS:
                    p.add_toxic(f"{preset}-{t.kind}-{stream}", t.kind, stream, **t.attributes)
        self.preset = preset

    def cut(self, mode: CutMode = "disable") -> None:
        """Cut the link: the proxies disabled, or every byte held by a ``timeout`` toxic (0: forever)."""
        for p in self.proxies:
            if mode == "disable":
                p.set_enabled(False)
            else:
                for stream in STREAMS:
                    p.add_toxic(f"{CUT_TOXIC}-{stream}", "timeout", stream, timeout=0)
        self.cut_mode = mode

    def restore(self) -> None:
        """Undo :meth:`cut`: the proxies enabled again / the timeout toxics removed."""
        for p in self.proxies:
            if self.cut_mode == "disable":
                p.set_enabled(True)
            elif self.cut_mode == "timeout":
                for stream in STREAMS:
                    p.remove_toxic(f"{CUT_TOXIC}-{stream}")
        self.cut_mode = None


def start_routers(link: RouterLink, robot: str, compute: str, cell: str,
                  env: Mapping[str, str]) -> dict[str, Proc]:
    """``router-robot`` on ``robot`` and ``router-compute`` on ``compute`` (``pickbus router``
    processes, each peering only through ``link``), with the deployment's link settings
    (:func:`deployment_router_env`) over ``env``. The compute router runs without shared memory: two
    hosts share none, and with it Zenoh would pass every large payload between the two routers as a
    shared-memory reference, so the link would carry none of the images."""
    base = {**env, **deployment_router_env()}
    cli = [sys.executable, "-m", "pickbus.cli.main", "router"]
    procs: dict[str, Proc] = {}
    for name, ep, peer in (("router-robot", robot, link.robot_peer), ("router-compute", compute, link.compute_peer)):
        shm = {"PICKBUS_SHARED_MEMORY": "0"} if name == "router-compute" else {}
        procs[name] = start_proc(name, [*cli, "--listen", ep, "--peers", peer, "--name", name, "--cell", cell],
                                 {**base, **shm})
    return procs
