"""The resource limits an entry runs under.

Input: :class:`Limits` (CPU seconds, address space in MiB, processes; 0 = no limit) and the entry's
command. Output: :func:`wrap` gives the command that runs it under them:
``python -m pickbus.tournament.limits --cpu S --memory MB --nproc N -- COMMAND...``, a preexec that
calls ``resource.setrlimit`` in the new process and then ``exec``s the entry (the launcher spawns
from a process with Zenoh's threads running, where a ``preexec_fn`` is unsafe; an exec wrapper is
the same preexec without that). Every process the entry starts inherits the limits.
:func:`limit_reason` reads an exit (code, log text) as the limit that ended it, if any.

- CPU (``RLIMIT_CPU``): SIGXCPU at S CPU seconds of one process, SIGKILL 5 s later.
- Memory (``RLIMIT_AS``): allocations beyond MB fail (Python: MemoryError).
- Processes (``RLIMIT_NPROC``): Linux counts every process and thread of the user, so the limit is
  set to the user's count when the entry starts plus N; root (CAP_SYS_RESOURCE) is not held to it.
"""

from __future__ import annotations

import argparse
import os
import resource
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

__all__ = ["Limits", "wrap", "limit_reason", "main", "DEFAULTS"]


@dataclass(frozen=True)
class Limits:
    """Per-entry limits; 0 is no limit."""

    cpu_s: int = 1800
    memory_mb: int = 6144
    nproc: int = 256


DEFAULTS = Limits()


def wrap(argv: Sequence[str], limits: Limits) -> tuple[str, ...]:
    """``argv`` (``pickbus ...`` is this interpreter's ``-m pickbus.cli.main``) run under ``limits``."""
    cmd = list(argv)
    if cmd and cmd[0] == "pickbus":
        cmd = [sys.executable, "-m", "pickbus.cli.main", *cmd[1:]]
    return (sys.executable, "-m", "pickbus.tournament.limits", "--cpu", str(limits.cpu_s),
            "--memory", str(limits.memory_mb), "--nproc", str(limits.nproc), "--", *cmd)


def _user_threads(uid: int) -> int:
    n = 0
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if d.stat().st_uid == uid:
                    n += len(os.listdir(d / "task"))
            except OSError:
                continue
    return n


def apply(limits: Limits) -> None:
    """Set the limits on this process (inherited by what it execs and starts)."""
    if limits.cpu_s > 0:
        resource.setrlimit(resource.RLIMIT_CPU, (limits.cpu_s, limits.cpu_s + 5))
    if limits.memory_mb > 0:
        size = limits.memory_mb * 1024 * 1024
        resource.setrlimit(resource.RLIMIT_AS, (size, size))
    if limits.nproc > 0:
        n = _user_threads(os.getuid()) + limits.nproc
        resource.setrlimit(resource.RLIMIT_NPROC, (n, n))


_MEMORY_TEXT = ("MemoryError", "Cannot allocate memory", "memory allocation of", "std::bad_alloc",
                "failed to allocate", "out of memory")
_NPROC_TEXT = ("can't start new thread", "Resource temporarily unavailable", "BlockingIOError")


def limit_reason(code: int, log_text: str, limits: Limits, cpu_used_s: float | None = None) -> str | None:
    """The limit that ended an entry that exited with ``code`` (log text ``log_text``, CPU seconds
    last seen ``cpu_used_s``), or None."""
    near_cpu = limits.cpu_s > 0 and cpu_used_s is not None and cpu_used_s >= limits.cpu_s - 2
    if code == -signal.SIGXCPU or (code == -signal.SIGKILL and near_cpu):
        return f"exceeded its CPU limit ({limits.cpu_s} CPU s; --cpu-limit)"
    if code != 0 and any(t in log_text for t in _MEMORY_TEXT):
        return f"exceeded its memory limit ({limits.memory_mb} MiB address space; --memory-limit)"
    if code != 0 and any(t in log_text for t in _NPROC_TEXT):
        return f"hit its process/thread limit (+{limits.nproc}; --nproc-limit) or ran out of memory"
    return None


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pickbus.tournament.limits",
                                description="Run a command under CPU, memory and process limits.")
    p.add_argument("--cpu", type=int, default=DEFAULTS.cpu_s, help="CPU seconds (0: none)")
    p.add_argument("--memory", type=int, default=DEFAULTS.memory_mb, help="address space, MiB (0: none)")
    p.add_argument("--nproc", type=int, default=DEFAULTS.nproc, help="more processes/threads (0: none)")
    p.add_argument("command", nargs=argparse.REMAINDER)
    ns = p.parse_args(argv)
    cmd = ns.command[1:] if ns.command[:1] == ["--"] else ns.command
    if not cmd:
        p.error("no command")
    apply(Limits(ns.cpu, ns.memory, ns.nproc))
    os.execvp(cmd[0], cmd)
    return 127  # not reached


if __name__ == "__main__":
    sys.exit(main())
