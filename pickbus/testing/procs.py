"""Real service processes for tests and benches: start one with its output in a log file, stop it
with SIGTERM (then SIGKILL), and the environment that points a process at a test bus. A whole
``pickbus`` command run for its JSON result (``pickbus match``, ``pickbus course run``):
:mod:`pickbus.testing.match_runner`.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

from pickbus.bus.config import BusConfig
from pickbus.launch import terminate

__all__ = ["Proc", "start_proc", "proc_env", "plain_env"]


class Proc:
    """A started process; its stdout and stderr go to ``log_path``."""

    def __init__(self, name: str, popen: subprocess.Popen[bytes], log_path: Path) -> None:
        self.name = name
        self.popen = popen
        self.log_path = log_path

    def log(self) -> str:
        """Everything the process has written so far."""
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, timeout_s: float = 20.0) -> int:
        """SIGTERM, wait up to ``timeout_s`` s, then SIGKILL; returns the exit code. (A service's
        clean stop joins its threads and closes its Zenoh session: beside a second test worker's
        match that once took perception over 10 s, and the kill failed the test.)"""
        return terminate(self.popen, timeout_s)


def start_proc(name: str, argv: list[str], env: dict[str, str] | None = None) -> Proc:
    """Start ``argv`` with ``env`` (default: this process's environment), output to a temp log file."""
    fd, path = tempfile.mkstemp(prefix=f"pickbus-{name}-", suffix=".log")
    os.close(fd)
    with open(path, "wb") as out:
        popen = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env or dict(os.environ))
    return Proc(name, popen, Path(path))


def proc_env(bus: BusConfig) -> dict[str, str]:
    """This process's environment with the router, cell and JSON logging of ``bus`` for a child."""
    env = dict(os.environ)
    env["PICKBUS_ROUTER"] = ",".join(bus.connect)
    env["PICKBUS_CELL"] = bus.cell
    env["PICKBUS_LOG_FORMAT"] = "json"
    return env


def plain_env() -> dict[str, str]:
    """This process's environment without the secure profile's variables (a plain, unauthenticated run)."""
    return {k: v for k, v in os.environ.items() if k not in ("PICKBUS_SECRETS", "PICKBUS_IDENTITY")}
