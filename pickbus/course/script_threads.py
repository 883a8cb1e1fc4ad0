"""Which threads are the course script's: their ``threading`` waits go on the bus clock.

A registry of thread idents shared by the script's clock (:mod:`pickbus.course.clock`, which patches
``threading`` and registers the threads the script starts) and the course layer's own threads that
run the script's callbacks (the session's state dispatcher, a ``rospy.Subscriber``'s): they adopt
themselves here without importing the clock. Thread-safe; nothing here blocks.
"""

from __future__ import annotations

import _thread
import threading

__all__ = ["adopt_thread", "disown_thread", "script_thread"]

_lock = _thread.allocate_lock()   # a raw lock: never a patched wait
_idents: set[int] = set()


def adopt_thread() -> None:
    """Count the calling thread (already registered with the barrier, e.g. by ``Node.spawn``) as a
    script thread: its ``threading`` waits go on the bus clock."""
    with _lock:
        _idents.add(threading.get_ident())


def disown_thread() -> None:
    """The calling thread (made a script thread by :func:`adopt_thread`) ends: no longer one (its
    ident may be reused by a thread that is not the script's)."""
    with _lock:
        _idents.discard(threading.get_ident())


def script_thread() -> bool:
    """The calling thread is one of the script's registered threads."""
    return threading.get_ident() in _idents
