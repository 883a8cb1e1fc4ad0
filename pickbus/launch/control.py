"""The launcher's control channel: ``pickbus swap`` talks to a running ``pickbus up`` / ``pickbus match``.

A supervised stack serves one Unix stream socket, ``<run dir>/launcher-<pid>.sock``, next to a
description ``launcher-<pid>.json`` (pid, cell, router endpoint, socket, services). The run dir is
``$PICKBUS_RUN_DIR``, default ``/tmp/pickbus-<uid>`` (mode 0700: only this user's processes talk to
its launchers). A request is one JSON line, the answer one JSON line:

* ``{"op": "list"}`` -> ``{"ok": true, "services": {name: pid}}``
* ``{"op": "swap", "service": NAME, "set": {KEY: VALUE}, "timeout_s": S}`` ->
  ``{"ok": bool, "message": ..., "old_pid": ..., "new_pid": ..., "stopped_first": bool, "wall_s": ...}``

A swap (:func:`swap`) starts the replacement with the old one's environment updated by ``set``,
waits until it is healthy (its own liveliness token and a RUNNING ServiceStatus carrying the new
process's pid: the old one's status does not count), then stops the old one. A service that commands
an arm (``strategy-*``, :data:`STOP_FIRST`) is stopped first, so two never command the arm; while
none runs the bridge brakes and holds (the lease), and the successor resumes the match (see
:mod:`services.strategy.resume`). A replacement that never becomes healthy is stopped and
the old one kept (for a stop-first swap the replacement stays, under its restart policy).
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import socketserver
import threading
import time
from pathlib import Path
from typing import Any, Iterator, Mapping

from pickbus import environment
from pickbus.bus import keys
from pickbus.bus.config import DEFAULT_CELL, DEFAULT_ROUTER, BusConfig
from pickbus.bus.node import Node
from pickbus.errors import BusError, BusTimeout, ConfigError
from pickbus.launch.health import LaunchError
from pickbus.launch.supervisor import Running, Stack
from pickbus.v1 import common_pb2

__all__ = ["ControlServer", "run_dir", "launchers", "request", "swap", "STOP_FIRST", "env_key"]

#: Services stopped before their replacement starts (they command an arm).
STOP_FIRST = ("strategy-",)


def run_dir() -> Path:
    """Where launchers put their sockets and descriptions (created, mode 0700)."""
    d = Path(os.environ.get("PICKBUS_RUN_DIR") or f"/tmp/pickbus-{os.getuid()}")
    d.mkdir(parents=True, exist_ok=True, mode=0o700)
    return d


def env_key(key: str) -> str:
    """``--set`` key -> environment variable: ``policy`` -> ``PICKBUS_POLICY``; a ``PICKBUS_<NAME>`` as is."""
    k = key.strip()
    if not k or not all(c.isalnum() or c == "_" for c in k):
        raise ConfigError(f"--set {key!r}: a key is letters, digits and _ (e.g. policy or PICKBUS_POLICY)")
    return k if k.isupper() else "PICKBUS_" + k.upper()


def _last_line(path: Path | None, limit: int = 300) -> str:
    """The last non-empty line of a service's log (why it exited), at most ``limit`` characters."""
    if path is None:
        return ""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    return lines[-1][:limit] if lines else ""


def _wait_running(node: Node, name: str, pid: int, alive: Any, timeout_s: float) -> str:
    """Wait until ``name``'s status says RUNNING from process ``pid``; why (raises LaunchError)."""
    sub = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, service=name, queue_size=1)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not alive():
                raise LaunchError(f"the replacement of {name} (pid {pid}) exited before it was healthy")
            try:
                m = sub.wait_latest(min(1.0, max(0.05, deadline - time.monotonic())),
                                    lambda m: m.pid == pid and m.state == common_pb2.ServiceStatus.RUNNING)
            except BusTimeout:
                continue
            if name in node.live_services(timeout_s=2.0):
                return f"{name} pid {m.pid} RUNNING (phase {m.phase or '-'})"
        raise LaunchError(f"the replacement of {name} (pid {pid}) was not healthy within {timeout_s:g} s")
    finally:
        sub.undeclare()


def swap(stack: Stack, name: str, settings: Mapping[str, str], timeout_s: float = 120.0) -> dict[str, Any]:
    """Replace ``name`` in ``stack`` (see the module doc); the answer's fields."""
    t0 = time.monotonic()
    env = {env_key(k): str(v) for k, v in settings.items()}
    environment.check(env)   # a misspelt setting: refused before anything is started
    cur = stack.find(name)
    if cur is None:
        raise LaunchError(f"{name} does not run in this stack (services: {', '.join(stack.active())})")
    stop_first = name.startswith(STOP_FIRST)
    cfg = BusConfig(cell=cur.env.get("PICKBUS_CELL") or DEFAULT_CELL,
                    connect=tuple(e for e in (cur.env.get("PICKBUS_ROUTER") or DEFAULT_ROUTER).split(",") if e))
    with Node(f"launcher-swap-{os.getpid()}", cfg, clock=False, liveliness=False) as node:
        old, new = stack.replace(name, env, stop_first=stop_first)
        try:
            why = _wait_running(node, name, new.popen.pid, lambda: not new.done and new.popen.poll() is None,
                                timeout_s)
        except LaunchError as exc:
            if not stop_first:
                stack.retire(new)
            last = _last_line(new.log_path)
            raise LaunchError(f"{exc}: {last}" if last else str(exc)) from None
    if not stop_first:
        stack.retire(old)
    return {"ok": True, "message": f"{name} swapped: {why}", "old_pid": old.popen.pid, "new_pid": new.popen.pid,
            "stopped_first": stop_first, "set": env, "wall_s": round(time.monotonic() - t0, 2)}


class _Handler(socketserver.StreamRequestHandler):
    server: "_Server"

    def handle(self) -> None:
        try:
            req = json.loads(self.rfile.readline(1 << 16) or b"{}")
            if not isinstance(req, dict):
                raise ConfigError("a request is a JSON object")
            ans = self.server.control.answer(req)
        except (ValueError, ConfigError, BusError) as exc:
            ans = {"ok": False, "message": str(exc)}
        self.wfile.write((json.dumps(ans) + "\n").encode())


class _Server(socketserver.ThreadingMixIn, socketserver.UnixStreamServer):
    daemon_threads = True
    control: "ControlServer"


class ControlServer:
    """Serves ``stack``'s control socket (a context manager; see the module doc)."""

    def __init__(self, stack: Stack, cell: str, endpoint: str | None) -> None:
        self.stack = stack
        self.cell = cell
        self.endpoint = endpoint
        self._lock = threading.Lock()  # one swap at a time
        d = run_dir()
        self.socket_path = d / f"launcher-{os.getpid()}.sock"
        self.info_path = d / f"launcher-{os.getpid()}.json"
        self._server: _Server | None = None

    def answer(self, req: Mapping[str, Any]) -> dict[str, Any]:
        op = req.get("op")
        if op == "list":
            with self.stack._lock:
                procs = {r.name: r.popen.pid for r in self.stack.running if not r.done}
            return {"ok": True, "cell": self.cell, "services": procs}
        if op == "swap":
            sets = req.get("set") or {}
            if not isinstance(sets, dict):
                raise ConfigError("set: an object of KEY: VALUE")
            with self._lock:
                try:
                    return swap(self.stack, str(req.get("service", "")), {str(k): str(v) for k, v in sets.items()},
                                float(req.get("timeout_s", 120.0)))
                except LaunchError as exc:
                    return {"ok": False, "message": str(exc)}
        return {"ok": False, "message": f"unknown op {op!r} (list, swap)"}

    def __enter__(self) -> "ControlServer":
        with contextlib.suppress(FileNotFoundError):
            self.socket_path.unlink()
        self._server = _Server(str(self.socket_path), _Handler)
        self._server.control = self
        threading.Thread(target=self._server.serve_forever, name="launcher-control", daemon=True).start()
        self.info_path.write_text(json.dumps({"pid": os.getpid(), "cell": self.cell, "endpoint": self.endpoint,
                                              "socket": str(self.socket_path)}))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
        for p in (self.socket_path, self.info_path):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def launchers(cell: str | None = None) -> list[dict[str, Any]]:
    """Descriptions of the running launchers (of ``cell`` if given); stale files are removed."""
    out = []
    for f in sorted(run_dir().glob("launcher-*.json")):
        try:
            info = json.loads(f.read_text())
        except (OSError, ValueError):
            continue
        if not isinstance(info, dict) or not _alive(int(info.get("pid", 0))):
            with contextlib.suppress(OSError):
                f.unlink()
            continue
        if cell is None or info.get("cell") == cell:
            out.append(info)
    return out


def request(socket_path: str, req: Mapping[str, Any], timeout_s: float) -> dict[str, Any]:
    """Send one request to a launcher's socket; its answer (ConfigError when unreachable)."""
    with contextlib.ExitStack() as es:
        s = es.enter_context(socket.socket(socket.AF_UNIX, socket.SOCK_STREAM))
        s.settimeout(timeout_s)
        try:
            s.connect(socket_path)
            s.sendall((json.dumps(dict(req)) + "\n").encode())
            f = es.enter_context(s.makefile("rb"))
            line = f.readline()
        except OSError as exc:
            raise ConfigError(f"launcher at {socket_path}: {exc}") from None
    try:
        ans = json.loads(line)
    except ValueError:
        raise ConfigError(f"launcher at {socket_path}: no answer") from None
    if not isinstance(ans, dict):
        raise ConfigError(f"launcher at {socket_path}: a bad answer")
    return ans


@contextlib.contextmanager
def serving(stack: Stack, cell: str, endpoint: str | None) -> Iterator[ControlServer]:
    """``with serving(stack, cell, endpoint):`` the control socket while the block runs."""
    with ControlServer(stack, cell, endpoint) as c:
        yield c
