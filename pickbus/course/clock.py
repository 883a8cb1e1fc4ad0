"""The script's time on the bus clock: ``time.time`` ... ``time.sleep``, and its threads under lockstep.

``pickbus course run`` (unless ``--wall-time-calls``) has the host call :func:`install` before the
script runs. From then on, in the script's process:

- ``time.time()`` / ``time.time_ns()`` are :data:`EPOCH_S` (2024-01-01 00:00 UTC) plus the match's
  sim time; ``time.monotonic()``, ``time.perf_counter()`` (and their ``_ns``) are the sim time in
  seconds. All of them read 0 (``EPOCH_S``) until the match starts (the script's ENTER: the world is
  held at 0 until then) and never go backwards. A fixed epoch keeps a seeded match a function of its
  seed, even for a script that seeds its random numbers from ``time.time()``.
- ``time.sleep(dt)`` sleeps ``dt`` bus seconds (:meth:`pickbus.bus.clock.BusClock.sleep`). Before
  the match starts there is no sim time to wait on: sleeps and timed waits then take wall time.
- Under ``--clock lockstep`` the script is a participant of the barrier (node ``strategy-<team>``):
  its main thread, and every thread it starts (``threading.Thread.start`` called from a script
  thread), is registered while it runs, so sim time stands still while any of them computes.
  ``threading.Condition.wait`` (so ``Event.wait``, ``Queue.get``, ``Semaphore.acquire``,
  ``Barrier.wait``, ``Timer``) and ``Thread.join`` in a script thread wait on the bus clock, with
  their timeouts in bus seconds (the timeout arithmetic of ``threading`` and ``queue`` reads the
  bus clock in those threads); a ``notify`` wakes the waiter as a message would (a new epoch of the
  barrier, so no tick passes before the woken thread runs).

What stays wall time: every call from the course layer, pickbus, Zenoh, logging (log records keep
their wall-clock stamps), ``threading``/``queue`` internals on threads that are not the script's
(the caller's module decides: :data:`WALL_MODULES`), a ``Condition.wait`` that pickbus or Zenoh
makes on a script thread (:data:`WALL_WAITERS`: the thread holds the barrier while it waits),
``time.process_time`` / ``thread_time`` (CPU time), ``datetime.datetime.now()`` and
``time.localtime()`` / ``strftime`` without an argument (C reads the system clock). Threads that ``concurrent.futures`` pools start are not registered (their
idle workers block in C, in ``queue.SimpleQueue.get``): work on them runs while sim time may pass.

A script thread that busy-waits on the clock (``while time.time() < t: pass``, or
``time_in_seconds()``, ``rospy.get_time()``: a common course idiom, since on the course's Gazebo sim
time ran while a script spun) would see no time pass under lockstep, where computing costs none.
So a script thread's read that returns the same bus time as its previous :data:`SPIN_READS` reads
is a spin: it first waits :data:`SPIN_STEP_S` of bus time (the next sim step), counted
``clock_spin_waits``. A spin thus steps through sim time, as it did in the course, and as a function
of the script's reads only (the same on any machine); a computation that reads the clock fewer
times in a row is not slowed.

A script thread blocked in something not patched (a bare ``Lock.acquire`` held by a thread waiting
on the bus clock, ``select``, a socket, ``subprocess``) holds the barrier: it counts as computing,
and after the coordinator's ``BUSY_GRACE_S`` (``bridge/sim/lockstep.py``, 120 wall s) the script is
dropped from the barrier (logged, counted ``lockstep_dropped``, shown in ``pickbus status``), the
match goes on without waiting for it, and it rejoins when it waits on the bus clock again (its next
marker).
"""

from __future__ import annotations

import _thread
import queue
import sys
import threading
import time as _time
import types
from typing import Any, Callable

from pickbus.course.session import CourseSession, current, note

__all__ = ["EPOCH_S", "WALL_MODULES", "WALL_WAITERS", "SPIN_READS", "SPIN_STEP_S", "install", "installed", "now_ns", "now_s",
           "script_now_ns", "script_now_s", "sleep", "register_main", "unregister_main", "adopt_thread",
           "disown_thread", "script_thread"]

#: ``time.time()`` of sim time 0: 2024-01-01 00:00:00 UTC
EPOCH_S = 1_704_067_200
#: callers from these modules (by ``__name__`` prefix) keep the real time functions
WALL_MODULES = ("pickbus", "zenoh", "logging", "threading", "concurrent", "queue", "asyncio", "selectors",
                "socket", "ssl", "subprocess", "multiprocessing", "importlib", "google", "runpy")
#: a timeout that never comes (bus s), for waits woken by a notification only
FOREVER_S = 1e8
#: the shortest timed wait on the bus clock, s (the next sim step ends it)
MIN_WAIT_S = 1e-6
#: reads of one unchanged bus time in a row by a script thread that make a spin (see the module doc)
SPIN_READS = 100
#: what a spinning read waits first, bus s (the next sim step ends it)
SPIN_STEP_S = 0.001

_real = types.SimpleNamespace(
    time=_time.time, time_ns=_time.time_ns, monotonic=_time.monotonic, monotonic_ns=_time.monotonic_ns,
    perf_counter=_time.perf_counter, perf_counter_ns=_time.perf_counter_ns, sleep=_time.sleep,
    start=threading.Thread.start, join=threading.Thread.join, wait=threading.Condition.wait,
    notify=threading.Condition.notify, threading_time=getattr(threading, "_time", _time.monotonic),
    queue_time=getattr(queue, "time", _time.monotonic))
_lock = _thread.allocate_lock()
_last_ns = 0
_script_threads: set[int] = set()  # idents of the registered script threads
_installed = False
_local = threading.local()


# -- the script's clock ----------------------------------------------------------------------------
def _session() -> CourseSession | None:
    return current()


def now_ns() -> int:
    """The script's bus time, ns: 0 until the sim's time runs, then sim time; never decreasing."""
    global _last_ns
    s = _session()
    ns = 0
    if s is not None and s.node.clock.source == "sim":
        ns = s.node.clock.now_ns()
    with _lock:
        if ns > _last_ns:
            _last_ns = ns
        return _last_ns


def now_s() -> float:
    return now_ns() * 1e-9


def script_now_ns() -> int:
    """:func:`now_ns` as the script reads it: under lockstep, in a script thread once the match runs,
    the read after :data:`SPIN_READS` reads of the same time first waits :data:`SPIN_STEP_S` of bus
    time (a spin on the clock; see the module doc)."""
    ns = now_ns()
    s = _session()
    if s is None or s.node.lockstep is None or not script_thread() or not _bus_running(s):
        return ns
    if ns != getattr(_local, "spin_ns", -1):
        _local.spin_ns, _local.spin_reads = ns, 1
        return ns
    _local.spin_reads += 1
    if _local.spin_reads <= SPIN_READS:
        return ns
    s.node.counters.inc("clock_spin_waits")
    sleep(SPIN_STEP_S)
    ns = now_ns()
    _local.spin_ns, _local.spin_reads = ns, 1
    return ns


def script_now_s() -> float:
    return script_now_ns() * 1e-9


def _bus_running(s: CourseSession | None) -> bool:
    """Waits are on the bus clock once the match started (before, the world is held: wall time)."""
    return s is not None and s.started and not s.node.clock.closed


def sleep(dt: float, interrupted: Callable[[], bool] | None = None) -> bool:
    """Sleep ``dt`` bus seconds (wall seconds before the match starts); False if ``interrupted()``
    came first (checked at every wake-up) or the clock closed."""
    if dt < 0:
        raise ValueError("sleep length must be non-negative")
    s = _session()
    if not _bus_running(s) or s is None:
        _real.sleep(dt)
        return not (interrupted is not None and interrupted())
    clock = s.node.clock
    end = clock.now_ns() + int(dt * 1e9)
    stop = interrupted or (lambda: False)
    with clock.cond:
        clock.wait(lambda: stop() or clock.now_ns() >= end, timeout_s=dt)
        return clock.now_ns() >= end and not stop()


# -- who is calling ----------------------------------------------------------------------------------
def _wall_caller(depth: int = 2) -> bool:
    """The function ``depth`` frames up belongs to a module that keeps wall time."""
    try:
        name = sys._getframe(depth).f_globals.get("__name__", "")
    except ValueError:
        return True
    return isinstance(name, str) and name.startswith(WALL_MODULES)


#: a ``Condition.wait`` whose first caller outside ``threading``/``queue`` (and this module's own
#: wrappers) is in one of these modules is pickbus's or Zenoh's own, on the script's thread: it waits
#: in wall time, and the thread holds the barrier meanwhile (zenoh-python's ``Thread.start`` of a
#: query's callback thread waits for it to start: as a bus wait, the script looked settled for that
#: instant, and a barrier completed before its query was sent, at a machine-dependent tick)
WALL_WAITERS = ("pickbus", "zenoh", "logging", "google")
_WAIT_INTERNALS = ("threading", "queue", __name__)


def _wall_waiter() -> bool:
    """The calling ``Condition.wait`` was made on behalf of :data:`WALL_WAITERS` code."""
    f: types.FrameType | None = sys._getframe(2)
    while f is not None:
        name = f.f_globals.get("__name__", "")
        if not isinstance(name, str):
            return False
        if name not in _WAIT_INTERNALS:
            return name.startswith(WALL_WAITERS)
        f = f.f_back
    return True


def script_thread() -> bool:
    """The calling thread is one of the script's registered threads."""
    return threading.get_ident() in _script_threads


def _p_time() -> float:
    return _real.time() if _wall_caller() else EPOCH_S + script_now_s()


def _p_time_ns() -> int:
    return _real.time_ns() if _wall_caller() else EPOCH_S * 1_000_000_000 + script_now_ns()


def _p_monotonic() -> float:
    return _real.monotonic() if _wall_caller() else script_now_s()


def _p_monotonic_ns() -> int:
    return _real.monotonic_ns() if _wall_caller() else script_now_ns()


def _p_perf_counter() -> float:
    return _real.perf_counter() if _wall_caller() else script_now_s()


def _p_perf_counter_ns() -> int:
    return _real.perf_counter_ns() if _wall_caller() else script_now_ns()


def _p_sleep(secs: float) -> None:
    if _wall_caller():
        _real.sleep(secs)
    else:
        sleep(float(secs))


def _timeout_clock_threading() -> float:
    """``threading``'s timeout arithmetic: the bus clock in a script thread once the match runs."""
    return now_s() if script_thread() and _bus_running(_session()) else float(_real.threading_time())


def _timeout_clock_queue() -> float:
    return now_s() if script_thread() and _bus_running(_session()) else float(_real.queue_time())


# -- threads -----------------------------------------------------------------------------------------
def register_main() -> None:
    """Count the calling (main) thread as a script thread: a lockstep participant's thread."""
    s = _session()
    if s is not None and s.node.lockstep is not None:
        s.node.lockstep.register("script-main")
        with _lock:
            _script_threads.add(threading.get_ident())


def adopt_thread() -> None:
    """Count the calling thread (already registered with the barrier, e.g. by ``Node.spawn``) as a
    script thread: its ``threading`` waits go on the bus clock."""
    with _lock:
        _script_threads.add(threading.get_ident())


def disown_thread() -> None:
    """The calling thread (made a script thread by :func:`adopt_thread`) ends: no longer one (its
    ident may be reused by a thread that is not the script's)."""
    with _lock:
        _script_threads.discard(threading.get_ident())


def unregister_main() -> None:
    """The script's main code is over: the barrier no longer waits for the main thread."""
    s = _session()
    with _lock:
        _script_threads.discard(threading.get_ident())
    if s is not None and s.node.lockstep is not None:
        s.node.lockstep.unregister()


def _p_start(self: threading.Thread) -> None:
    """``Thread.start`` from a script thread under lockstep: the new thread is registered from
    before ``start`` returns (the starter is busy until then) until its ``run`` ends."""
    s = _session()
    agent = s.node.lockstep if s is not None else None
    if agent is None or not script_thread() or _wall_caller():
        _real.start(self)
        return
    run = self.run
    ready: list[bool] = []
    box: Any = self

    def bootstrap() -> None:
        agent.register(self.name)
        with _lock:
            _script_threads.add(threading.get_ident())
        with agent.cond:
            ready.append(True)
            agent.cond.notify_all()
        try:
            run()
        finally:
            box._pickbus_finished = True
            with _lock:
                _script_threads.discard(threading.get_ident())
            agent.wake()        # a joiner runs again before any tick passes
            agent.unregister()

    box._pickbus_finished = False
    box.run = bootstrap
    with agent.cond:
        _local.wall = True   # Thread.start's own wait for the thread must not look like a bus wait
        try:
            _real.start(self)
        finally:
            _local.wall = False
        while not ready:
            agent.cond.wait(0.01)   # the node's condition: not a bus wait, this thread stays busy


def _p_join(self: threading.Thread, timeout: float | None = None) -> None:
    """``Thread.join`` of a registered script thread, from a script thread: a bus-clock wait."""
    s = _session()
    box: Any = self
    if (s is None or not script_thread() or not _bus_running(s) or self is threading.current_thread()
            or not hasattr(box, "_pickbus_finished") or (timeout is not None and timeout <= 0)):
        _real.join(self, timeout)
        return
    clock = s.node.clock
    with clock.cond:
        done = clock.wait(lambda: bool(box._pickbus_finished),
                          timeout_s=FOREVER_S if timeout is None else max(MIN_WAIT_S, timeout))
    if done:
        _real.join(self)   # its run is over: only the thread's own teardown is left


def _p_wait(self: Any, timeout: float | None = None) -> bool:
    """``Condition.wait`` in a script thread once the match runs: the waiter's lock is polled on the
    bus clock (woken by :func:`_p_notify`), the timeout in bus seconds."""
    s = _session()
    if (s is None or not script_thread() or not _bus_running(s) or self is s.node.clock.cond
            or getattr(_local, "wall", False) or _wall_waiter()):
        return bool(_real.wait(self, timeout))
    if not self._is_owned():
        raise RuntimeError("cannot wait on un-acquired lock")
    clock = s.node.clock
    waiter = _thread.allocate_lock()
    waiter.acquire()
    self._waiters.append(waiter)
    self._pickbus_waiters = getattr(self, "_pickbus_waiters", 0) + 1
    saved = self._release_save()
    got = False
    try:
        got = waiter.acquire(False)
        if not got and (timeout is None or timeout > 0):
            # at least MIN_WAIT_S: a caller's remaining time left by float rounding (queue's
            # ``endtime - time()`` = 1e-17 at the deadline) must let the clock move, not spin
            with clock.cond:
                got = clock.wait(lambda: waiter.acquire(False),
                                 timeout_s=FOREVER_S if timeout is None else max(MIN_WAIT_S, float(timeout)))
        return got
    finally:
        self._acquire_restore(saved)
        self._pickbus_waiters -= 1
        if not got:
            try:
                self._waiters.remove(waiter)
            except ValueError:
                pass


def _p_notify(self: Any, n: int = 1) -> None:
    _real.notify(self, n)
    if getattr(self, "_pickbus_waiters", 0) > 0:   # a script thread waits on it on the bus clock
        s = _session()
        if s is not None and s.node.lockstep is not None:
            s.node.lockstep.wake()


# -- installing --------------------------------------------------------------------------------------
def install() -> None:
    """Put the script's process on the bus clock (see the module doc); a second call does nothing.
    The session must exist (the host makes it first) for the threads to be registered."""
    global _installed
    if _installed:
        return
    _installed = True
    t: Any = _time
    t.time, t.time_ns = _p_time, _p_time_ns
    t.monotonic, t.monotonic_ns = _p_monotonic, _p_monotonic_ns
    t.perf_counter, t.perf_counter_ns = _p_perf_counter, _p_perf_counter_ns
    t.sleep = _p_sleep
    th: Any = threading
    th.Thread.start, th.Thread.join = _p_start, _p_join
    th.Condition.wait, th.Condition.notify = _p_wait, _p_notify
    th._time = _timeout_clock_threading
    q: Any = queue
    q.time = _timeout_clock_queue
    s = _session()
    if s is not None and s.node.lockstep is not None:
        note("the script's time.time/monotonic/perf_counter/sleep run on the bus clock; it is a lockstep "
             "participant (its threads too)")
    else:
        note("the script's time.time/monotonic/perf_counter/sleep run on the bus clock")


def installed() -> bool:
    return _installed
