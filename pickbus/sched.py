"""Real-time scheduling for the control path's processes (gateway, router), where the system permits it.

:func:`raise_priority` asks for ``SCHED_FIFO`` at a priority (Linux: the calling thread, and the
threads it starts afterwards inherit it); without the permission (no root, no ``CAP_SYS_NICE``, no
``RLIMIT_RTPRIO``) it tries a lower nice value instead, and failing that leaves the scheduling as it
is. It never raises: the gateway runs either way, and it says what it got.
"""

from __future__ import annotations

import os

__all__ = ["raise_priority"]

#: nice value tried when SCHED_FIFO is not permitted (needs CAP_SYS_NICE too; else nothing changes)
FALLBACK_NICE = -10


def raise_priority(priority: int) -> str:
    """SCHED_FIFO at ``priority`` (1-99) for the calling thread; 0: leave it. What it got, as text:
    ``SCHED_FIFO <p>``, ``nice <n>`` or ``default (<why>)``."""
    if priority <= 0:
        return "default (not asked)"
    setter = getattr(os, "sched_setscheduler", None)
    if setter is not None:
        try:
            p = min(int(priority), os.sched_get_priority_max(os.SCHED_FIFO))
            setter(0, os.SCHED_FIFO, os.sched_param(p))
            return f"SCHED_FIFO {p}"
        except OSError as e:
            why = e.strerror or str(e)
    else:
        why = "no sched_setscheduler on this system"
    try:
        now = os.nice(0)
        if now > FALLBACK_NICE:
            os.nice(FALLBACK_NICE - now)
            return f"nice {FALLBACK_NICE} (SCHED_FIFO: {why})"
    except OSError:
        pass
    return f"default (SCHED_FIFO: {why})"
