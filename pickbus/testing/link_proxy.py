"""A TCP relay that stands for the cable between two meshed routers, to cut it (the faults bench's
``mesh-cut``: each router's link to the other through one)."""

from __future__ import annotations

import threading
import time
from typing import Any

from pickbus.bus.config import free_port

__all__ = ["LinkProxy"]


class LinkProxy:
    """A TCP relay from ``listen`` (127.0.0.1:port) to ``target``: one router's link to its peer.
    :meth:`cut` closes every relayed connection and refuses new ones for a while (a cable pulled)."""

    def __init__(self, target_port: int) -> None:
        import socket as _s

        self._socket = _s
        self.target = ("127.0.0.1", target_port)
        self.port = free_port()
        self._lock = threading.Lock()
        self._conns: list[Any] = []
        self._cut_until = 0.0
        self._stop = threading.Event()
        self._srv = _s.create_server(("127.0.0.1", self.port))
        self._srv.settimeout(0.2)
        threading.Thread(target=self._accept, name="link-proxy", daemon=True).start()

    @property
    def endpoint(self) -> str:
        return f"tcp/127.0.0.1:{self.port}"

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                c, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            if time.monotonic() < self._cut_until:
                c.close()
                continue
            try:
                u = self._socket.create_connection(self.target, timeout=2.0)
            except OSError:
                c.close()
                continue
            u.settimeout(None)
            with self._lock:
                self._conns += [c, u]
            for a, b in ((c, u), (u, c)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, a: Any, b: Any) -> None:
        try:
            while True:
                data = a.recv(65536)
                if not data:
                    break
                b.sendall(data)
        except OSError:
            pass
        for s in (a, b):
            try:
                s.close()
            except OSError:
                pass

    def cut(self, seconds: float) -> None:
        """Drop the link now and refuse it for ``seconds`` wall s."""
        self._cut_until = time.monotonic() + seconds
        with self._lock:
            conns, self._conns = self._conns, []
        for s in conns:
            try:
                s.shutdown(self._socket.SHUT_RDWR)
                s.close()
            except OSError:
                pass

    def close(self) -> None:
        self._stop.set()
        self.cut(0.0)
        self._srv.close()
