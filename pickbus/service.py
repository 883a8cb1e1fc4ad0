"""What every service process shares: common flags (with environment fallbacks), structured logs,
a bus node with its liveliness token and status, the services it needs (DEGRADED while one is
gone), and a clean stop on SIGTERM/SIGINT.

A service's ``main`` looks like::

    def run(args):
        cfg = ServiceSettings.from_args(args)    # flags, then PICKBUS_* variables, read once
        with ServiceRuntime("kinematics", cfg) as rt:
            ...declare endpoints on rt.node...
            rt.wait()          # until SIGTERM / SIGINT
        return 0

Every status it publishes (the service's own ``status_fn``, or a plain RUNNING one) is completed
here: ``restarts`` and, after a restart, ``last_error`` from the launcher (``PICKBUS_RESTARTS``,
``PICKBUS_LAST_EXIT``, read into :class:`pickbus.settings.ServiceSettings`), the message rates in and out over the last period, and, while a service in
``needs`` has no liveliness token, state DEGRADED with ``state_reason`` naming it (republished at
once when a need goes or returns).
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import types
from typing import Callable, Sequence

from pickbus.bus.config import BusConfig
from pickbus.bus.deps import Dependencies
from pickbus.bus.node import Node
from pickbus.log import kv, setup_logging
from pickbus.settings import ServiceSettings
from pickbus.v1 import common_pb2

__all__ = ["ServiceRuntime", "watch_launcher"]


def watch_launcher(on_gone: Callable[[], None], launcher_pid: int | None = None,
                   period_s: float = 0.5) -> threading.Thread | None:
    """Call ``on_gone`` once if the launcher that started this process dies (even by SIGKILL).

    The launcher (:mod:`pickbus.launch`) runs each service in its own process group, so a signal to
    the launcher's group does not reach it; it passes its pid in ``PICKBUS_LAUNCHER_PID`` and the
    service stops itself when it is no longer that process's child (reparented). None when not
    started by a launcher. ``launcher_pid``: the settings' (default: read from the variable now).
    """
    if launcher_pid is None:
        raw = os.environ.get("PICKBUS_LAUNCHER_PID", "")
        launcher_pid = int(raw) if raw.isdigit() else 0
    if not launcher_pid:
        return None
    launcher = launcher_pid

    def watch() -> None:
        while os.getppid() == launcher:
            time.sleep(period_s)
        logging.getLogger("pickbus.service").warning("launcher gone: stopping", extra=kv(launcher_pid=launcher))
        on_gone()

    t = threading.Thread(target=watch, name="launcher-watch", daemon=True)
    t.start()
    return t


class ServiceRuntime:
    """Logging + Node + signal handling + dependency watch for one service process.

    settings: the service's, read by ``XSettings.from_args`` (which refused an unknown ``PICKBUS_*``
    name); its bus fields are used here. needs: the services it depends on (names or ``a|b``
    alternatives, see :mod:`pickbus.bus.deps`); ``settings.needs`` (``PICKBUS_NEEDS``) replaces them.
    """

    def __init__(self, default_name: str, settings: ServiceSettings, *, clock: bool = True,
                 status_fn: Callable[[], common_pb2.ServiceStatus] | None = None,
                 needs: Sequence[str] = ()) -> None:
        self.settings = settings
        self.name = settings.name or default_name
        setup_logging(self.name, settings.log_level, settings.log_format)
        self.log = logging.getLogger(f"pickbus.{self.name}")
        self.stop = threading.Event()
        self.config = BusConfig.from_env(cell=settings.cell, connect=settings.router)
        self.node = Node(self.name, self.config, clock=clock)
        if self.node.lockstep is not None:  # the main thread sets the service up: the barrier waits for it
            self.node.lockstep.register("main")
        self._prev: dict[int, object] = {}
        for sig in (signal.SIGTERM, signal.SIGINT):
            self._prev[sig] = signal.signal(sig, self._on_signal)
        self._status_fn = status_fn or self.node.status_message
        self.restarts = settings.restarts
        self._last_exit = settings.last_exit
        self._rate_mark = (time.monotonic(), 0, 0)
        self.deps = Dependencies(self.node, settings.needs_or(needs), lambda _missing: self.node.publish_status_now())
        self.node.start_status(self._status)
        watch_launcher(self._stop_now, settings.launcher_pid)
        self.log.info("started", extra=kv(cell=self.node.cell, router=",".join(self.config.connect)))

    def _status(self) -> common_pb2.ServiceStatus:
        """The service's status, completed with restarts, rates and its dependencies' state."""
        msg = self._status_fn()
        msg.restarts = self.restarts
        if not msg.last_error and self._last_exit:
            msg.last_error = self._last_exit
        t, c = time.monotonic(), self.node.counters
        t0, rx0, tx0 = self._rate_mark
        rx, tx = c.get("received"), c.get("published")
        if t > t0:
            msg.rate_in_hz, msg.rate_out_hz = (rx - rx0) / (t - t0), (tx - tx0) / (t - t0)
        self._rate_mark = (t, rx, tx)
        why = self.deps.reason()
        if why:
            if msg.state == common_pb2.ServiceStatus.RUNNING:
                msg.state = common_pb2.ServiceStatus.DEGRADED
            msg.state_reason = f"{msg.state_reason}; {why}" if msg.state_reason else why
        return msg

    def _on_signal(self, signum: int, frame: types.FrameType | None) -> None:
        self.log.info("stopping", extra=kv(signal=signal.Signals(signum).name))
        self.stop.set()
        self.node.clock.close()

    def _stop_now(self) -> None:
        self.stop.set()
        self.node.clock.close()

    def detach(self) -> None:
        """The main thread's set-up is over (its logic runs on :meth:`Node.spawn` threads): under
        lockstep the barrier no longer waits for it. :meth:`wait` does this first."""
        if self.node.lockstep is not None:
            self.node.lockstep.unregister()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until asked to stop (True) or until ``timeout_s`` (False)."""
        self.detach()
        return self.stop.wait(timeout_s)

    def close(self) -> None:
        self.deps.close()
        self.node.close()
        self.log.info("stopped", extra=kv(cpu_s=round(time.process_time(), 2)))

    def __enter__(self) -> "ServiceRuntime":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
