"""A bus for tests and benches, plain or ``secure`` (user/password + mutual TLS + the generated ACL).

>>> with TestBus(tmp, cell="c1", secure=True) as tb:          # doctest: +SKIP
...     with Node("ctl", tb.config("tests")) as node: ...       # authenticates as the identity "tests"
...     sim = start_proc("sim", [...], env=tb.env())            # a child: PICKBUS_SECRETS, router, cell
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

from pickbus.bus.config import BusConfig, free_port
from pickbus.security import make_secrets
from pickbus.testing.procs import Proc, proc_env, start_proc

__all__ = ["TestBus", "wait_port"]


def wait_port(endpoint: str, timeout_s: float = 30.0) -> None:
    """Until something accepts TCP connections on ``endpoint`` (``tcp/host:port`` or ``tls/...``)."""
    import socket
    host, port = endpoint.split("/", 1)[1].rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            with socket.create_connection((host, int(port)), timeout=0.5):
                return
        except OSError:
            time.sleep(0.1)
    raise TimeoutError(f"nothing listens on {endpoint} after {timeout_s} s")


class TestBus:
    """A ``pickbus router`` process on a free loopback port in ``cell``; with ``secure``, a secrets
    folder in ``tmp`` (every identity, the ACL for ``cell``) that the router and every config use;
    ``tls=False``: user/password and the ACL without mutual TLS, ``usrpwd=False``: no user/password,
    ``acl=False``: no ACL (variants to tell the costs apart)."""

    __test__ = False   # not a pytest class

    def __init__(self, tmp: Path, cell: str, *, secure: bool, subject: str = "both", tls: bool = True,
                 usrpwd: bool = True, acl: bool = True) -> None:
        self.cell = cell
        self.secure = secure
        self.secrets = tmp / "secrets" if secure else None
        if self.secrets is not None:
            make_secrets(self.secrets, cell, subject=subject if tls and usrpwd else ("user" if usrpwd else "cert"))
            if not tls:   # user/password and the ACL over plain TCP (no certificates in the folder)
                for cert in self.secrets.glob("*/cert.pem"):
                    cert.unlink()
            if not usrpwd:   # mutual TLS without user/password (no passwords, no user dictionary)
                for pw in (*self.secrets.glob("*/password"), self.secrets / "router" / "users.txt"):
                    pw.unlink()
            if not acl:   # authentication only: the router enforces no ACL
                (self.secrets / "router" / "acl.json").unlink()
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.router: Proc = start_proc("router", [sys.executable, "-m", "pickbus.cli.main", "router", "--listen",
                                                  self.endpoint], env=self.env())
        wait_port(self.endpoint)

    def config(self, identity: str = "tests") -> BusConfig:
        """A client config of ``identity`` (its credentials under ``secure``; ignored otherwise)."""
        cfg = BusConfig(cell=self.cell, connect=(self.endpoint,), secrets=str(self.secrets or ""))
        return dataclasses.replace(cfg, identity=identity) if self.secure else cfg

    def env(self) -> dict[str, str]:
        """A child process's environment: this bus's router and cell, and its secrets (or none)."""
        env = proc_env(BusConfig(cell=self.cell, connect=(self.endpoint,), secrets=""))
        env.pop("PICKBUS_SECRETS", None)
        env.pop("PICKBUS_IDENTITY", None)
        if self.secrets is not None:
            env["PICKBUS_SECRETS"] = str(self.secrets)
        return env

    def close(self) -> None:
        self.router.stop()

    def __enter__(self) -> "TestBus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
