"""Toxiproxy, the fault-injection TCP proxy, as a real process driven through its HTTP API.

:class:`ToxiproxyServer` starts ``toxiproxy-server`` (built pinned by ``make toxiproxy`` into
``$PICKBUS_CACHE/toxiproxy-v2.11.0/``; :func:`find_binary` says where it looks) on a free
127.0.0.1 port and stops it; :class:`Toxiproxy` is the client of its HTTP API (standard library
only: ``http.client``), :class:`Proxy` one proxy of it: ``listen`` -> ``upstream`` TCP, enabled or
disabled, with toxics added and removed by name. Toxic types and attributes are Toxiproxy's own
(https://github.com/Shopify/toxiproxy#toxics): ``latency`` (``latency``, ``jitter`` ms),
``bandwidth`` (``rate`` KB/s), ``slicer`` (``average_size``, ``size_variation`` bytes, ``delay``
us), ``timeout`` (``timeout`` ms, 0 = hold forever), ``reset_peer`` (``timeout`` ms).

Inputs: the binary, ports from :func:`pickbus.bus.config.free_port`. Outputs: the server's log file
(:attr:`ToxiproxyServer.log_path`), every API call logged as ``toxiproxy`` key=value lines.
"""

from __future__ import annotations

import http.client
import json
import logging
import os
import shutil
import time
from pathlib import Path
from typing import Any, Literal

from pickbus.bus.config import free_port
from pickbus.log import kv
from pickbus.testing.procs import Proc, start_proc

__all__ = ["VERSION", "MAKE_TARGET", "ToxiproxyError", "find_binary", "Toxiproxy", "Proxy", "ToxiproxyServer",
           "Stream"]

VERSION = "v2.11.0"  #: the pinned release (the Makefile's TOXIPROXY_VERSION)
MAKE_TARGET = "make toxiproxy"  #: what builds the binary
BINARY = "toxiproxy-server"
Stream = Literal["upstream", "downstream"]

log = logging.getLogger("pickbus.toxiproxy")


class ToxiproxyError(RuntimeError):
    """The API refused a call, or the server did not come up."""


def find_binary() -> Path | None:
    """``$PICKBUS_TOXIPROXY``, else ``$PICKBUS_CACHE/toxiproxy-<VERSION>/toxiproxy-server`` (the
    Makefile's build; PICKBUS_CACHE defaults to ``~/.cache/pickbus``), else ``toxiproxy-server`` on
    PATH; None when none is an executable file."""
    env = os.environ.get("PICKBUS_TOXIPROXY")
    cache = Path(os.environ.get("PICKBUS_CACHE") or Path.home() / ".cache" / "pickbus")
    on_path = shutil.which(BINARY)
    for cand in (env, str(cache / f"toxiproxy-{VERSION}" / BINARY), on_path):
        if cand and os.access(cand, os.X_OK) and Path(cand).is_file():
            return Path(cand)
    return None


class Toxiproxy:
    """The HTTP API of a Toxiproxy server at ``host:port``."""

    def __init__(self, host: str, port: int, timeout_s: float = 30.0) -> None:
        self.host, self.port, self.timeout_s = host, port, timeout_s

    def call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        """One request; the decoded JSON answer (None for an empty one). Raises ToxiproxyError on a
        status >= 300 with the server's message."""
        conn = http.client.HTTPConnection(self.host, self.port, timeout=self.timeout_s)
        try:
            data = json.dumps(body).encode() if body is not None else None
            conn.request(method, path, body=data, headers={"Content-Type": "application/json"} if data else {})
            resp = conn.getresponse()
            text = resp.read().decode(errors="replace")
        except OSError as exc:
            raise ToxiproxyError(f"toxiproxy at {self.host}:{self.port}: {method} {path}: {exc}") from exc
        finally:
            conn.close()
        if resp.status >= 300:
            raise ToxiproxyError(f"toxiproxy {method} {path}: HTTP {resp.status}: {text.strip()}")
        return json.loads(text) if text.strip() else None

    def version(self) -> str:
        """The server's version (``v2.11.0``; ``git`` for a build without the Makefile's ldflags)."""
        out = self.call("GET", "/version")
        return str(out.get("version", out)) if isinstance(out, dict) else str(out)

    def create(self, name: str, listen: str, upstream: str, enabled: bool = True) -> "Proxy":
        """A new proxy ``name`` accepting on ``listen`` (``host:port``) and connecting to ``upstream``."""
        self.call("POST", "/proxies", {"name": name, "listen": listen, "upstream": upstream, "enabled": enabled})
        log.info("toxiproxy", extra=kv(op="create", proxy=name, listen=listen, upstream=upstream))
        return Proxy(self, name, listen, upstream)

    def proxies(self) -> dict[str, Any]:
        out: dict[str, Any] = self.call("GET", "/proxies")
        return out

    def reset(self) -> None:
        """Every proxy enabled, every toxic removed."""
        self.call("POST", "/reset")
        log.info("toxiproxy", extra=kv(op="reset"))


class Proxy:
    """One proxy of a :class:`Toxiproxy` server."""

    def __init__(self, api: Toxiproxy, name: str, listen: str, upstream: str) -> None:
        self.api, self.name, self.listen, self.upstream = api, name, listen, upstream

    def set_enabled(self, enabled: bool) -> None:
        """Disabled: every open connection is closed and new ones are refused; enabled: accepting again."""
        self.api.call("POST", f"/proxies/{self.name}", {"enabled": enabled})
        log.info("toxiproxy", extra=kv(op="enable" if enabled else "disable", proxy=self.name))

    def add_toxic(self, name: str, kind: str, stream: Stream = "downstream", toxicity: float = 1.0,
                  **attributes: int) -> None:
        """Toxic ``name`` of type ``kind`` on ``stream`` (downstream: upstream -> client)."""
        self.api.call("POST", f"/proxies/{self.name}/toxics",
                      {"name": name, "type": kind, "stream": stream, "toxicity": toxicity, "attributes": attributes})
        log.info("toxiproxy", extra=kv(op="add_toxic", proxy=self.name, toxic=name, type=kind, stream=stream,
                                       **attributes))

    def remove_toxic(self, name: str) -> None:
        self.api.call("DELETE", f"/proxies/{self.name}/toxics/{name}")
        log.info("toxiproxy", extra=kv(op="remove_toxic", proxy=self.name, toxic=name))

    def toxics(self) -> list[dict[str, Any]]:
        out: list[dict[str, Any]] = self.api.call("GET", f"/proxies/{self.name}/toxics")
        return out

    def clear(self) -> None:
        """Remove every toxic of this proxy, the last added first (removing a toxic waits for the chunk
        it holds to move on: on a saturated link that takes a while, hence the client's long timeout)."""
        for t in reversed(self.toxics()):
            self.remove_toxic(str(t["name"]))

    def listen_port(self) -> int:
        return int(self.listen.rsplit(":", 1)[1])


class ToxiproxyServer:
    """``toxiproxy-server`` on 127.0.0.1 and a free port (context manager); :attr:`api` its client.

    Raises :class:`ToxiproxyError` when the binary is missing (naming :data:`MAKE_TARGET`) or the
    API does not answer within ``timeout_s``."""

    def __init__(self, binary: Path | None = None, timeout_s: float = 10.0) -> None:
        exe = binary or find_binary()
        if exe is None:
            raise ToxiproxyError(f"toxiproxy-server {VERSION} not found: build it with `{MAKE_TARGET}`")
        self.port = free_port()
        self.proc: Proc = start_proc("toxiproxy", [str(exe), "-host", "127.0.0.1", "-port", str(self.port)])
        self.log_path = self.proc.log_path
        self.api = Toxiproxy("127.0.0.1", self.port)
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.version = self.api.version()
                break
            except ToxiproxyError:
                if not self.proc.alive() or time.monotonic() > deadline:
                    self.proc.stop()
                    raise ToxiproxyError(f"toxiproxy-server did not answer on 127.0.0.1:{self.port}:\n"
                                         f"{self.proc.log()[-2000:]}") from None
                time.sleep(0.05)
        log.info("toxiproxy", extra=kv(op="started", port=self.port, version=self.version, pid=self.proc.popen.pid))

    def proxy(self, name: str, upstream: str, listen_port: int | None = None) -> Proxy:
        """A proxy from a free 127.0.0.1 port (or ``listen_port``) to ``upstream`` (``host:port``)."""
        return self.api.create(name, f"127.0.0.1:{listen_port or free_port()}", upstream)

    def stop(self) -> int:
        return self.proc.stop(5.0)

    def __enter__(self) -> "ToxiproxyServer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
