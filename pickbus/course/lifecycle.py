"""Shutdown of the script's process, as ``rospy`` knows it: ``is_shutdown``, ``on_shutdown``,
``signal_shutdown``. The host calls :func:`shutdown` on SIGTERM / SIGINT and when the script ends."""

from __future__ import annotations

import sys
import threading
from typing import Callable

__all__ = ["is_shutdown", "on_shutdown", "shutdown", "reason", "wait"]

_event = threading.Event()
_lock = threading.Lock()
_hooks: list[Callable[..., object]] = []
_reason = ""


def is_shutdown() -> bool:
    return _event.is_set()


def reason() -> str:
    return _reason


def wait(timeout_s: float | None = None) -> bool:
    """Block until shutdown (wall seconds); True if it happened."""
    return _event.wait(timeout_s)


def on_shutdown(hook: Callable[..., object]) -> None:
    """Call ``hook`` once at shutdown (rospy passes no argument; neither do we)."""
    with _lock:
        _hooks.append(hook)


def shutdown(why: str) -> None:
    """Mark the process as shutting down and run the hooks once (their errors are printed)."""
    global _reason
    with _lock:
        if _event.is_set():
            return
        _reason = why
        _event.set()
        hooks = list(_hooks)
        _hooks.clear()
    for h in hooks:
        try:
            h()
        except Exception as exc:  # a hook's failure must not stop the others
            print(f"[pickbus] on_shutdown hook {h!r} failed: {exc!r}", file=sys.stderr, flush=True)
