"""One Zenoh session config for every pickbus process.

Defaults: client mode connecting to the embedded router at ``tcp/127.0.0.1:7447``, multicast and
gossip scouting off (nothing leaves loopback unless configured). Environment: ``PICKBUS_CELL``,
``PICKBUS_ROUTER`` (comma-separated endpoints), ``PICKBUS_ZENOH_MODE`` (client | peer | router),
``PICKBUS_LISTEN`` (router/peer listen endpoints), ``PICKBUS_ROUTER_PEERS`` (a router's
connect endpoints: the other routers of a cell spread over several hosts; Zenoh routes between
them, and each side retries a lost peer forever), ``PICKBUS_SHARED_MEMORY`` (``0``: no Zenoh shared
memory; default on, Zenoh's default: a large payload between two sessions of one machine travels
as a shared-memory reference, not over the link. Two hosts never share memory, so a two-host cell
emulated on one machine, e.g. through Toxiproxy, sets it to ``0`` on one host's router, which keeps
the router-to-router link carrying every byte), ``PICKBUS_LINK_LEASE_MS`` (the session's Zenoh
transport lease: a link from which nothing, not even a keep-alive, arrived for this long is closed,
and the tokens of whoever was behind it vanish; default Zenoh's 10,000 ms. A link that stalls with
its TCP connection open, as a Wi-Fi link out of range does, is noticed only then; the two-host
deployment's routers set 1,000).

Security (the ``secure`` profile, :mod:`pickbus.security`): ``PICKBUS_SECRETS`` names a folder made
by ``pickbus certs`` (mounted secrets, never in the repository). A session then authenticates as its
identity (the node name, or ``PICKBUS_IDENTITY``; :func:`pickbus.security.identities.identity_for`)
with Zenoh's user/password (``<dir>/<identity>/password``) and mutual TLS (``<dir>/ca.pem``,
``<dir>/<identity>/cert.pem`` + ``key.pem``; every ``tcp/`` endpoint becomes ``tls/``); a router
also loads the user dictionary (``<dir>/router/users.txt``) and the ACL (``<dir>/router/acl.json``).
Explicit settings: ``PICKBUS_USER``, ``PICKBUS_PASSWORD`` or ``PICKBUS_PASSWORD_FILE``,
``PICKBUS_TLS_CA``, ``PICKBUS_TLS_CERT``, ``PICKBUS_TLS_KEY``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
from pathlib import Path
from typing import Any

from pickbus import environment
from pickbus.errors import ConfigError

__all__ = ["BusConfig", "free_port", "DEFAULT_ROUTER", "DEFAULT_CELL"]

DEFAULT_ROUTER = "tcp/127.0.0.1:7447"
DEFAULT_CELL = "default"
_MODES = ("client", "peer", "router")
_LISTS = ("connect", "listen", "peers")


@dataclasses.dataclass(frozen=True)
class BusConfig:
    """How a process joins the bus.

    cell: the cell name, the second chunk of every key (``pickbus/<cell>/...``).
    mode: ``client`` (default: talk through the router), ``peer`` or ``router``.
    connect: endpoints to connect to (the router's listen endpoints).
    listen: endpoints to listen on (router mode, or peers).
    peers: router mode only: other routers to connect to (a mesh of routers, one per host).
    user, password: Zenoh user/password authentication (client side; a router: to its peers).
    tls_ca, tls_cert, tls_key: PEM files for mutual TLS (the CA that signs every certificate, this
        session's certificate and key); with them, ``tcp/`` endpoints are used as ``tls/``.
    users_file, acl_file: router only: the user/password dictionary and the ACL (JSON) it enforces.
    secrets: a ``pickbus certs`` folder the other security fields are filled from by
        :meth:`for_identity` (default: ``PICKBUS_SECRETS``).
    identity: whose credentials to take from ``secrets`` (default: the node's, see ``for_identity``).
    shared_memory: Zenoh's shared-memory transport (default: ``PICKBUS_SHARED_MEMORY``, on unless
        ``0``/``off``/``false``/``no``); a link uses it only when both of its ends have it on.
    lease_ms: the transport lease (ms; 0: Zenoh's default, 10,000; default: ``PICKBUS_LINK_LEASE_MS``):
        a silent link is closed after it, keep-alives go every quarter of it.
    """

    cell: str = DEFAULT_CELL
    mode: str = "client"
    connect: tuple[str, ...] = (DEFAULT_ROUTER,)
    listen: tuple[str, ...] = ()
    peers: tuple[str, ...] = ()
    user: str = ""
    password: str = dataclasses.field(default="", repr=False)
    tls_ca: str = ""
    tls_cert: str = ""
    tls_key: str = ""
    users_file: str = ""
    acl_file: str = ""
    secrets: str = dataclasses.field(default_factory=lambda: os.environ.get("PICKBUS_SECRETS", ""))
    identity: str = ""
    shared_memory: bool = dataclasses.field(default_factory=lambda: _shared_memory_from_env())
    lease_ms: int = dataclasses.field(default_factory=lambda: environment.milliseconds("PICKBUS_LINK_LEASE_MS"))

    def __post_init__(self) -> None:
        if self.mode not in _MODES:
            raise ConfigError(f"zenoh mode {self.mode!r} is not one of {', '.join(_MODES)}")
        if not self.cell or "/" in self.cell or "*" in self.cell or "@" in self.cell:
            raise ConfigError(f"cell name {self.cell!r} must be one non-empty key chunk without / * @")
        if self.lease_ms < 0 or 0 < self.lease_ms < 100:
            raise ConfigError(f"transport lease {self.lease_ms} ms: 0 (Zenoh's default) or at least 100 ms")

    @classmethod
    def from_env(cls, **overrides: Any) -> "BusConfig":
        """Config from PICKBUS_* environment variables; non-None keyword overrides win."""
        env_connect = os.environ.get("PICKBUS_ROUTER")
        env_listen = os.environ.get("PICKBUS_LISTEN")
        env_peers = os.environ.get("PICKBUS_ROUTER_PEERS")
        base: dict[str, Any] = {
            "cell": os.environ.get("PICKBUS_CELL", DEFAULT_CELL),
            "mode": os.environ.get("PICKBUS_ZENOH_MODE", "client"),
            "connect": tuple(e for e in env_connect.split(",") if e) if env_connect else (DEFAULT_ROUTER,),
            "listen": tuple(e for e in env_listen.split(",") if e) if env_listen else (),
            "peers": tuple(e for e in env_peers.split(",") if e) if env_peers else (),
            "user": os.environ.get("PICKBUS_USER", ""),
            "password": _password_from_env(),
            "tls_ca": os.environ.get("PICKBUS_TLS_CA", ""),
            "tls_cert": os.environ.get("PICKBUS_TLS_CERT", ""),
            "tls_key": os.environ.get("PICKBUS_TLS_KEY", ""),
        }
        for k, v in overrides.items():
            if k not in base:
                raise ConfigError(f"unknown bus config key {k!r}; valid: {', '.join(base)}")
            if v is not None:
                base[k] = tuple(v) if k in _LISTS and not isinstance(v, str) else v
                if isinstance(base[k], str) and k in _LISTS:
                    base[k] = tuple(e for e in str(v).split(",") if e)
        return cls(**base)

    @property
    def secure(self) -> bool:
        """True when this session authenticates (user/password or mutual TLS)."""
        return bool(self.user or self.tls_cert or self.users_file or self.acl_file)

    def for_identity(self, identity: str) -> "BusConfig":
        """This config with the credentials of ``identity`` from :attr:`secrets` filled in (fields
        already set win); unchanged without a secrets folder. A router takes the folder's ``router``
        entry and its user dictionary and ACL."""
        if not self.secrets:
            return self
        d = Path(self.secrets)
        if not d.is_dir():
            raise ConfigError(f"PICKBUS_SECRETS={self.secrets}: no such folder (make one with `pickbus certs`)")
        who = "router" if self.mode == "router" else (self.identity or identity)
        mine = d / who
        upd: dict[str, Any] = {}
        if not self.user and (mine / "password").is_file():
            upd["user"], upd["password"] = who, (mine / "password").read_text().strip()
        if not self.tls_cert and (mine / "cert.pem").is_file() and (d / "ca.pem").is_file():
            upd.update(tls_ca=str(d / "ca.pem"), tls_cert=str(mine / "cert.pem"), tls_key=str(mine / "key.pem"))
        if self.mode == "router":
            if not self.users_file and (d / "router" / "users.txt").is_file():
                upd["users_file"] = str(d / "router" / "users.txt")
            if not self.acl_file and (d / "router" / "acl.json").is_file():
                upd["acl_file"] = str(d / "router" / "acl.json")
        if not upd and not (self.user or self.tls_cert):
            raise ConfigError(f"PICKBUS_SECRETS={self.secrets} has no credentials for {who!r} "
                              f"(`pickbus certs --out {self.secrets} --services {who}`)")
        return dataclasses.replace(self, **upd)

    def _endpoints(self, eps: tuple[str, ...]) -> list[str]:
        """``tcp/`` endpoints as ``tls/`` when mutual TLS is configured."""
        if not self.tls_cert:
            return list(eps)
        return ["tls/" + e[4:] if e.startswith("tcp/") else e for e in eps]

    def _security(self, conf: dict[str, Any]) -> None:
        transport: dict[str, Any] = {}
        usrpwd: dict[str, str] = {}
        if self.user:
            usrpwd.update(user=self.user, password=self.password)
        if self.mode == "router" and self.users_file:
            usrpwd["dictionary_file"] = self.users_file
        if usrpwd:
            transport["auth"] = {"usrpwd": usrpwd}
        if self.tls_cert:
            tls: dict[str, Any] = {"root_ca_certificate": self.tls_ca, "enable_mtls": True,
                                   "connect_certificate": self.tls_cert, "connect_private_key": self.tls_key}
            if self.mode != "client":
                tls.update(listen_certificate=self.tls_cert, listen_private_key=self.tls_key)
            transport["link"] = {"tls": tls}
        if transport:
            conf["transport"] = transport
        if self.mode == "router" and self.acl_file:
            try:
                conf["access_control"] = json.loads(Path(self.acl_file).read_text())
            except (OSError, ValueError) as exc:
                raise ConfigError(f"ACL file {self.acl_file}: {exc}") from exc

    def zenoh_json(self) -> str:
        """The Zenoh config as JSON5 text."""
        conf: dict[str, Any] = {
            "mode": self.mode,
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        }
        if self.mode == "router":
            conf["listen"] = {"endpoints": self._endpoints(self.listen or self.connect)}
            # the other routers of the cell (none: a single router); retried forever, also after a loss
            conf["connect"] = {"endpoints": self._endpoints(self.peers), "timeout_ms": -1, "exit_on_failure": False}
        else:
            conf["connect"] = {"endpoints": self._endpoints(self.connect)}
            if self.listen:
                conf["listen"] = {"endpoints": self._endpoints(self.listen)}
            elif self.mode == "client":
                conf["listen"] = {"endpoints": []}
        if self.mode == "client":
            # keep retrying the router for a while instead of failing at once at start-up
            conf["connect"]["timeout_ms"] = 10000
            conf["connect"]["exit_on_failure"] = True
        self._security(conf)
        if not self.shared_memory:
            conf.setdefault("transport", {})["shared_memory"] = {"enabled": False}
        if self.lease_ms:
            conf.setdefault("transport", {})["link"] = {"tx": {"lease": self.lease_ms, "keep_alive": 4}}
        return json.dumps(conf)


def _shared_memory_from_env() -> bool:
    """``PICKBUS_SHARED_MEMORY``: off for ``0``, ``off``, ``false``, ``no``; on otherwise (and unset)."""
    return os.environ.get("PICKBUS_SHARED_MEMORY", "1").strip().lower() not in ("0", "off", "false", "no")


def _password_from_env() -> str:
    """``PICKBUS_PASSWORD``, or the first line of the file ``PICKBUS_PASSWORD_FILE`` (a mounted secret)."""
    pw = os.environ.get("PICKBUS_PASSWORD", "")
    f = os.environ.get("PICKBUS_PASSWORD_FILE", "")
    if not pw and f:
        try:
            pw = Path(f).read_text().strip()
        except OSError as exc:
            raise ConfigError(f"PICKBUS_PASSWORD_FILE={f}: {exc}") from exc
    return pw


def free_port() -> int:
    """A TCP port on 127.0.0.1 free at the time of the call (for tests and benchmarks)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])
