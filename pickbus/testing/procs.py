"""Real service processes for tests and benches: start one with its output in a log file, stop it
with SIGTERM (then SIGKILL), the environment that points a process at a test bus, and a whole
``pickbus match`` run for its JSON result.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, NamedTuple

from pickbus.bus.config import BusConfig
from pickbus.launch import terminate

__all__ = ["Proc", "start_proc", "proc_env", "MATCH_TIMEOUT_S", "MatchRun", "plain_env", "run_match", "CourseRun",
           "run_course"]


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

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, wait up to ``timeout_s`` s, then SIGKILL; returns the exit code."""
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


MATCH_TIMEOUT_S = 1600.0  #: wall s a test's match may take (a loaded machine runs far slower than real time)


class MatchRun(NamedTuple):
    """A finished ``pickbus match``: the arguments it ran with (without ``--json``) and its JSON result."""

    args: list[str]
    result: dict[str, Any]


class CourseRun(NamedTuple):
    """A finished ``pickbus course run``: the process (its output) and the script's own log
    (``strategy-<team>.log`` of the run's logs folder; "" when there is none)."""

    proc: subprocess.CompletedProcess[str]
    script_log: str


def run_course(script: Path, args: list[str], logs: Path, cwd: Path, team: str = "blue",
               timeout_s: float = 1200.0) -> CourseRun:
    """``pickbus course run SCRIPT --team TEAM ARGS --logs LOGS --json`` as a child process in ``cwd``."""
    p = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "course", "run", str(script), "--team", team,
                        *args, "--logs", str(logs), "--json"],
                       capture_output=True, text=True, timeout=timeout_s, cwd=cwd)
    log = logs / f"strategy-{team}.log"
    return CourseRun(p, log.read_text() if log.exists() else "")


def run_match(args: list[str], env: dict[str, str] | None = None,
              timeout_s: float = MATCH_TIMEOUT_S) -> dict[str, Any]:
    """``pickbus match ARGS --json`` as a child process; its JSON result (the last ``{`` line).

    The match is told to give up 100 s before ``timeout_s`` (``--wall-timeout``), so that a slow run
    ends with its own error and its services stopped instead of being killed. The result has
    ``_rc`` (the exit code) and ``_stderr`` (the tail of the match's log stream) added, for
    assertions. Raises RuntimeError with the output's tail when the match printed no JSON result."""
    argv = [sys.executable, "-m", "pickbus.cli.main", "match", *args, "--json",
            "--wall-timeout", str(max(60.0, timeout_s - 100.0))]
    p = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout_s)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"no JSON result from {' '.join(args)} (rc {p.returncode}):\n"
                           f"{p.stdout[-2000:]}\n{p.stderr[-3000:]}")
    out: dict[str, Any] = json.loads(lines[-1])
    out["_rc"] = p.returncode
    out["_stderr"] = p.stderr[-3000:]
    return out
