"""The local launcher's supervisor: a stack of compose services run as local processes.

:class:`Stack` starts services in dependency order (waiting for each ``service_healthy`` and
``service_completed_successfully`` condition), each in its own process group; with ``supervise``
it keeps them running by their compose ``restart`` policy (``no``, ``on-failure[:N]``, ``always``,
``unless-stopped``) with an exponential backoff, tells each restarted process its restart count
(``PICKBUS_RESTARTS``) and why it last exited (``PICKBUS_LAST_EXIT``), and reports every exit and
restart. :meth:`Stack.stop` stops them in reverse start order: SIGTERM to the group, SIGKILL after
the service's ``stop_grace_period``. A launcher killed outright (SIGKILL) cannot do that: each
service is given ``PICKBUS_LAUNCHER_PID`` and stops itself once it is orphaned
(:func:`pickbus.service.watch_launcher`).

``PICKBUS_ROUTER`` and ``PICKBUS_LISTEN`` point at ``endpoint`` when one is given (a loopback port
of the caller's, so several stacks can run at once); otherwise compose's own values stand.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Mapping, Sequence

from pickbus import environment
from pickbus.errors import ConfigError
from pickbus.launch.graph import ServiceDef, start_order
from pickbus.launch.health import Interrupted, LaunchError, wait_healthy
from pickbus.launch.logs import LogStream
from pickbus.launch.procs import describe_exit, kill_group, spawn, terminate_group

__all__ = ["Stack", "Running", "RestartPolicy", "BACKOFF_S", "STABLE_S"]

#: first restart delay and its cap, wall s; the delay doubles with each exit after a short run
BACKOFF_S = (0.5, 30.0)
#: a run at least this long (wall s) counts as stable: the next restart starts from the first delay
STABLE_S = 10.0
_LAUNCHER_ENV = ("PICKBUS_LISTEN", "PICKBUS_RESTARTS", "PICKBUS_LAST_EXIT", "PICKBUS_LAUNCHER_PID")


@dataclass(frozen=True)
class RestartPolicy:
    """A compose restart policy: ``mode`` no | always | on-failure | unless-stopped; ``max_retries``
    (``on-failure:N``) or None for no limit."""

    mode: str = "no"
    max_retries: int | None = None

    @classmethod
    def parse(cls, text: str) -> "RestartPolicy":
        mode, _, n = str(text).strip().partition(":")
        if mode not in ("no", "always", "on-failure", "unless-stopped") or (n and mode != "on-failure"):
            raise ConfigError(f"restart policy {text!r}: use no, on-failure[:N], always or unless-stopped")
        try:
            return cls(mode, int(n) if n else None)
        except ValueError:
            raise ConfigError(f"restart policy {text!r}: N in on-failure:N must be an integer") from None

    def wants(self, code: int, restarts: int) -> bool:
        """Restart after exit ``code`` with ``restarts`` restarts so far?"""
        if self.mode == "no" or (self.mode == "on-failure" and code == 0):
            return False
        return self.max_retries is None or restarts < self.max_retries

    def __str__(self) -> str:
        return self.mode + (f":{self.max_retries}" if self.max_retries is not None else "")


@dataclass(eq=False)
class Running:
    """One service of a stack: its current process and what it was started with.

    restarts: restarts so far; exits: every exit code seen (negative: killed by that signal);
    restart_at: when a pending restart is due (monotonic s); done: exited and not coming back.
    """

    svc: ServiceDef
    popen: "subprocess.Popen[bytes]"
    log_path: Path | None
    argv: list[str]
    env: dict[str, str]
    policy: RestartPolicy
    restarts: int = 0
    started: float = field(default_factory=time.monotonic)
    exits: list[int] = field(default_factory=list)
    restart_at: float | None = None
    done: bool = False
    quick_exits: int = 0

    @property
    def name(self) -> str:
        return self.svc.name


def _wait_listening(endpoint: str, timeout_s: float) -> bool:
    """Wait until ``tcp/HOST:PORT`` accepts connections (the router is up), at most ``timeout_s`` wall s."""
    host, _, port = endpoint.split(",")[0].split("/", 1)[-1].rpartition(":")
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with socket.create_connection((host.strip("[]"), int(port)), timeout=1.0):
                return True
        except (OSError, ValueError):
            time.sleep(0.1)
    return False


class Stack:
    """Services of ``graph`` as local processes (a context manager: leaving it stops them).

    endpoint: the router's loopback endpoint (None: compose's); log_dir: each service's output in
    ``<name>.log`` (None: none); base_env: the environment services start from (default: this
    process's); supervise: honour restart policies (``restart`` overrides some, e.g. ``{"sim": "no"}``);
    console: also stream every line, prefixed, to this log stream; on_event: called with each
    launcher report (started, exited, restarting, healthy).
    """

    def __init__(self, endpoint: str | None, log_dir: Path | None, graph: Mapping[str, ServiceDef],
                 base_env: Mapping[str, str] | None = None, *, supervise: bool = False,
                 restart: Mapping[str, str] | None = None, console: LogStream | None = None,
                 on_event: Callable[[str], None] | None = None) -> None:
        self.endpoint = endpoint
        self.log_dir = log_dir
        self.graph = dict(graph)
        self.base_env = dict(os.environ if base_env is None else base_env)
        for k in _LAUNCHER_ENV:
            self.base_env.pop(k, None)
        self.supervise = supervise
        self.console = console
        self.on_event = on_event
        self.running: list[Running] = []
        self.events: list[str] = []
        self._policies = {n: RestartPolicy.parse((restart or {}).get(n, s.restart)) for n, s in self.graph.items()}
        self._restarts: dict[str, int] = {}
        self._healthy: set[tuple[str, int]] = set()
        self._lock = threading.RLock()
        self._abort = threading.Event()
        self._closing = threading.Event()
        self._thread: threading.Thread | None = None

    # -- starting ------------------------------------------------------------------------------
    def start(self, names: Sequence[str], overrides: Mapping[str, Mapping[str, str]] | None = None,
              extra_args: Mapping[str, Sequence[str]] | None = None) -> None:
        """Start ``names`` and their dependencies not yet running, each after its conditions hold.

        overrides: extra environment per service; extra_args: arguments appended to its command.
        Raises LaunchError when a condition fails, Interrupted when :meth:`abort` is called meanwhile.
        """
        order = start_order(self.graph, names)
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
        for n in order:
            if self._abort.is_set():
                raise Interrupted(f"stopped before {n} was started")
            if self.find(n) is not None:
                continue
            svc = self.graph[n]
            self._wait_conditions(svc, overrides or {})
            env = self._environment(svc, overrides or {})
            # a misspelt PICKBUS_* name would stop the service at its start, again at each restart
            environment.check(env)
            argv = list(svc.command)
            if argv[0] == "pickbus":
                argv = [sys.executable, "-m", "pickbus.cli.main", *argv[1:]]
            argv += list((extra_args or {}).get(n, ()))
            log_path = self.log_dir / f"{n}.log" if self.log_dir is not None else None
            popen = self._spawn(n, argv, env, log_path)
            with self._lock:
                self.running.append(Running(svc, popen, log_path, argv, env, self._policies[n]))
            self._report(f"{n} started (pid {popen.pid})")
            if "PICKBUS_LISTEN" in svc.environment:  # the router (or a listening peer) of the graph
                _wait_listening(env["PICKBUS_LISTEN"], 30.0)
        if self.supervise and self._thread is None:
            self._closing.clear()
            self._thread = threading.Thread(target=self._supervise, name="supervisor", daemon=True)
            self._thread.start()

    def _environment(self, svc: ServiceDef, overrides: Mapping[str, Mapping[str, str]]) -> dict[str, str]:
        env = dict(self.base_env)
        env.update(svc.environment)
        if self.endpoint:
            env["PICKBUS_ROUTER"] = self.endpoint
            if "PICKBUS_LISTEN" in svc.environment:
                env["PICKBUS_LISTEN"] = self.endpoint
        env["PICKBUS_NAME"] = svc.environment.get("PICKBUS_NAME", svc.name)  # sim-match runs as `sim`
        env["PICKBUS_LAUNCHER_PID"] = str(os.getpid())  # a service stops itself if this process dies
        env.update(overrides.get(svc.name, {}))
        return env

    def _wait_conditions(self, svc: ServiceDef, overrides: Mapping[str, Mapping[str, str]]) -> None:
        """Block until each of ``svc``'s depends_on conditions holds (compose semantics)."""
        for d, cond in svc.conditions.items():
            dep = self.graph[d]
            r = self.find(d)
            if cond == "service_healthy" and dep.health.argv:
                key = (d, r.popen.pid if r is not None else 0)
                if key in self._healthy:
                    continue
                # a dependency outside this stack (--except) is expected to run elsewhere
                env = r.env if r is not None else self._environment(dep, overrides)
                why = wait_healthy(d, dep.health, env, (lambda: not r.done) if r is not None else (lambda: True),
                                   self._abort)
                self._healthy.add(key)
                self._report(f"{d} is healthy: {why}")
            elif cond == "service_completed_successfully" and r is not None:
                while r.popen.poll() is None:
                    if self._abort.wait(0.2):
                        raise Interrupted(f"stopped while waiting for {d} to complete")
                if r.popen.returncode != 0:
                    raise LaunchError(f"{svc.name} needs {d} to complete successfully: "
                                      f"{describe_exit(r.popen.returncode)}")

    def _spawn(self, name: str, argv: list[str], env: Mapping[str, str], log_path: Path | None
               ) -> "subprocess.Popen[bytes]":
        if self.console is not None:
            popen = spawn(argv, env, subprocess.PIPE)
            out: IO[bytes] | None = popen.stdout
            if out is not None:
                self.console.follow(name, out, log_path)
            return popen
        if log_path is None:
            return spawn(argv, env, subprocess.DEVNULL)
        with open(log_path, "ab") as f:
            return spawn(argv, env, f)

    def _report(self, text: str) -> None:
        self.events.append(text)
        if self.console is not None:
            self.console.say(text)
        if self.on_event is not None:
            self.on_event(text)

    # -- supervision ---------------------------------------------------------------------------
    def _supervise(self) -> None:
        while not self._closing.wait(0.2):
            self.poll()

    def poll(self) -> None:
        """Notice exits and start due restarts (the supervisor thread calls this every 0.2 s)."""
        now = time.monotonic()
        with self._lock:
            for r in self.running:
                if r.done or self._closing.is_set():
                    continue
                if r.restart_at is not None:
                    if now >= r.restart_at:
                        self._respawn(r, now)
                    continue
                code = r.popen.poll()
                if code is None:
                    continue
                kill_group(r.popen.pid, signal.SIGKILL)  # anything it spawned and left behind
                r.exits.append(code)
                if now - r.started >= STABLE_S:
                    r.quick_exits = 0
                if self.supervise and r.policy.wants(code, r.restarts):
                    delay = min(BACKOFF_S[1], BACKOFF_S[0] * 2 ** r.quick_exits)
                    r.quick_exits += 1
                    r.restart_at = now + delay
                    self._report(f"{r.name} exited ({describe_exit(code)}); restart {r.restarts + 1} in "
                                 f"{delay:.1f} s (restart: {r.policy})")
                else:
                    r.done = True
                    self._report(f"{r.name} exited ({describe_exit(code)}); not restarted (restart: {r.policy})")

    def _respawn(self, r: Running, now: float) -> None:
        r.restarts += 1
        self._restarts[r.name] = r.restarts
        r.env["PICKBUS_RESTARTS"] = str(r.restarts)
        r.env["PICKBUS_LAST_EXIT"] = (f"{describe_exit(r.exits[-1])} at "
                                      f"{time.strftime('%Y-%m-%dT%H:%M:%SZ', time.gmtime())}")
        r.popen = self._spawn(r.name, r.argv, r.env, r.log_path)
        r.started, r.restart_at = now, None
        self._report(f"{r.name} restarted (pid {r.popen.pid}, restart {r.restarts})")

    # -- queries -------------------------------------------------------------------------------
    def find(self, name: str) -> Running | None:
        with self._lock:
            return next((r for r in self.running if r.name == name), None)

    def alive(self) -> dict[str, bool]:
        """Each service's process is running right now (False also while a restart is pending)."""
        with self._lock:
            return {r.name: r.popen.poll() is None for r in self.running}

    def finished(self, name: str) -> bool:
        """``name`` has exited for good: not running and no restart coming (never started: False)."""
        r = self.find(name)
        if r is None:
            return False
        if not self.supervise:
            return r.popen.poll() is not None
        self.poll()
        return r.done

    def restarts(self) -> dict[str, int]:
        """Restarts per service that was restarted at least once (also after it was stopped)."""
        with self._lock:
            return dict(self._restarts)

    def active(self) -> list[str]:
        """Services running or about to be restarted."""
        self.poll()
        with self._lock:
            return [r.name for r in self.running if not r.done and (r.restart_at is not None or r.popen.poll() is None)]

    # -- stopping ------------------------------------------------------------------------------
    def abort(self) -> None:
        """Make a :meth:`start` in progress give up (Interrupted) at its next step; then call stop."""
        self._abort.set()

    def kill_all(self) -> None:
        """SIGKILL every service's group at once (a second Ctrl-C)."""
        self._closing.set()
        with self._lock:
            for r in self.running:
                kill_group(r.popen.pid, signal.SIGKILL)

    def stop_one(self, name: str, timeout_s: float | None = None) -> int | None:
        """Stop one service for good (no restart); its exit code, None if it was not in the stack."""
        with self._lock:
            r = self.find(name)
            if r is None:
                return None
            self.running.remove(r)
        return terminate_group(r.popen, r.svc.stop_grace_s if timeout_s is None else timeout_s)

    def replace(self, name: str, env: Mapping[str, str], *, stop_first: bool) -> tuple[Running, Running]:
        """Start a new process of ``name`` with its environment updated by ``env`` (a swap; the
        command stays compose's): (old, new). ``stop_first``: the old one is stopped (SIGTERM, grace)
        before the new one starts, so the two never run together; otherwise both run until
        :meth:`retire` stops the old one (once the new one is healthy). The new one is supervised with
        the same restart policy and keeps the old one's restart count. LaunchError if ``name`` does not
        run in this stack."""
        with self._lock:
            old = self.find(name)
            if old is None or old.done:
                raise LaunchError(f"{name} does not run in this stack")
            if stop_first:
                self.running.remove(old)
        if stop_first:
            code = terminate_group(old.popen, old.svc.stop_grace_s)
            self._report(f"{name} stopped for a swap ({describe_exit(code)})")
        new_env = dict(old.env)
        new_env.update(env)
        popen = self._spawn(name, old.argv, new_env, old.log_path)
        new = Running(old.svc, popen, old.log_path, old.argv, new_env, old.policy, restarts=old.restarts)
        with self._lock:
            self.running.append(new)
        self._report(f"{name} started as a replacement (pid {popen.pid})")
        return old, new

    def retire(self, r: Running) -> int:
        """Stop one process of the stack for good (the old one of a swap, or a failed replacement)."""
        with self._lock:
            if r in self.running:
                self.running.remove(r)
        code = terminate_group(r.popen, r.svc.stop_grace_s)
        self._report(f"{r.name} pid {r.popen.pid} stopped ({describe_exit(code)})")
        return code

    def stop(self, timeout_s: float | None = None) -> dict[str, int]:
        """Stop everything in reverse start order (SIGTERM to each group, SIGKILL after ``timeout_s``,
        default each service's stop_grace_period); each service's exit code (-9: had to be killed)."""
        self._closing.set()
        self._abort.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)
        self._thread = None
        with self._lock:
            runs = list(reversed(self.running))
            self.running.clear()
        codes = {r.name: terminate_group(r.popen, r.svc.stop_grace_s if timeout_s is None else timeout_s)
                 for r in runs}
        for r in runs:
            if codes[r.name] != 0 or self.supervise:
                self._report(f"{r.name} stopped ({describe_exit(codes[r.name])})")
        self._abort.clear()
        return codes

    def __enter__(self) -> "Stack":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()
