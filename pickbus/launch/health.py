"""Waiting for a service's compose healthcheck to pass (``depends_on: condition: service_healthy``).

A ``pickbus health NAME`` check is run in the launcher's own process (the same probe, without a
Python start-up per try); any other check runs as a command with the service's environment.
"""

from __future__ import annotations

import argparse
import subprocess
import threading
import time
from typing import Callable, Mapping

from pickbus.bus.config import DEFAULT_CELL, DEFAULT_ROUTER, BusConfig
from pickbus.cli import health as health_cli
from pickbus.errors import ConfigError
from pickbus.launch.graph import HealthCheck

__all__ = ["LaunchError", "Interrupted", "check_once", "wait_healthy"]


class LaunchError(ConfigError):
    """A service of the stack could not be started (a dependency never became healthy, ...)."""


class Interrupted(LaunchError):
    """The stack is being stopped while it was still starting."""


def check_once(check: HealthCheck, env: Mapping[str, str]) -> tuple[bool, str]:
    """Run ``check`` once against the service whose environment is ``env``: (passed, one-line why)."""
    argv = check.argv
    if argv[:2] == ("pickbus", "health"):
        p = argparse.ArgumentParser(add_help=False)
        health_cli.add_arguments(p)
        a = p.parse_args(list(argv[2:]))
        connect = tuple(e for e in (a.router or env.get("PICKBUS_ROUTER") or DEFAULT_ROUTER).split(",") if e)
        cfg = BusConfig(cell=a.cell or env.get("PICKBUS_CELL") or DEFAULT_CELL, connect=connect,
                        secrets=env.get("PICKBUS_SECRETS", ""))   # the service's, not this process's
        v = health_cli.probe(a.service or env.get("PICKBUS_NAME", ""), cfg, min(a.timeout, check.timeout_s))
        return v.healthy, v.reason
    try:
        r = subprocess.run(list(argv), env=dict(env), capture_output=True, text=True, timeout=check.timeout_s)
    except subprocess.TimeoutExpired:
        return False, f"{' '.join(argv)}: no answer within {check.timeout_s:g} s"
    except OSError as exc:
        return False, f"{' '.join(argv)}: {exc}"
    lines = (r.stdout + r.stderr).strip().splitlines()
    return r.returncode == 0, lines[-1] if lines else f"exit code {r.returncode}"


def wait_healthy(name: str, check: HealthCheck, env: Mapping[str, str], running: Callable[[], bool],
                 abort: threading.Event, patience_s: float | None = None) -> str:
    """Retry ``check`` until it passes (returns its reason), for at most ``patience_s`` wall s (default:
    compose's start period plus its retries). LaunchError when it never passes or ``running()``
    turns False (the service exited for good); Interrupted when ``abort`` is set."""
    deadline = time.monotonic() + (check.patience_s if patience_s is None else patience_s)
    why = "not checked yet"
    while True:
        if abort.is_set():
            raise Interrupted(f"stopped while waiting for {name} to be healthy")
        if not running():
            raise LaunchError(f"{name} exited before it was healthy ({why})")
        ok, why = check_once(check, env)
        if ok:
            return why
        if time.monotonic() >= deadline:
            raise LaunchError(f"dependency {name} is unhealthy: {why}")
        abort.wait(0.5)
