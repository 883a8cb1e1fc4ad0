"""A minimal ``rospy`` for course solutions: what they call, on the bus clock.

Provided: ``get_param`` / ``has_param`` (the runner's parameters, ``KeyError`` when missing and
no default is given), ``init_node``, ``sleep``, ``Time`` (``now``, ``to_sec``), ``Duration``,
``get_time``, ``get_rostime``, ``is_shutdown``, ``Rate``, ``spin``, ``loginfo`` / ``logwarn`` /
``logerr`` / ``logdebug`` / ``logfatal``, ``on_shutdown``, ``signal_shutdown``,
``ROSException``, ``ROSInterruptException``, and ``Publisher`` / ``Subscriber`` (in
:mod:`pickbus.course.topics`: the cell's joint states and cameras under the course's names, and
the script's own topics). Time is the bus clock (sim time in a match, 0 until it
starts: :mod:`pickbus.course.clock`), as ROS time is under ``use_sim_time``, with or without
``--wall-time-calls`` (that flag is about the ``time`` module); every sleep is one bus-clock wait. Anything else raises :class:`~pickbus.course.UnsupportedCall`
(a ``NotImplementedError``) naming the call: :func:`unsupported`.
"""

from __future__ import annotations

import sys
import time as _time
from typing import Any, Callable

from pickbus.course import UnsupportedCall, lifecycle
from pickbus.course.params import normalise, params

__all__ = ["get_param", "has_param", "init_node", "sleep", "Time", "Duration", "get_time", "get_rostime",
           "is_shutdown", "Rate", "spin", "loginfo", "logwarn", "logerr", "logdebug", "logfatal", "on_shutdown",
           "signal_shutdown", "ROSException", "ROSInterruptException", "unsupported", "SUPPORTED", "node_name"]

_MISSING = object()
#: the node's name as ``init_node`` gave it (``~name`` topics resolve under it), ``/unnamed`` before
_node = {"name": "/unnamed"}


class ROSException(Exception):
    """rospy's base exception."""


class ROSInterruptException(ROSException, KeyboardInterrupt):
    """Raised by :func:`sleep` and :meth:`Rate.sleep` when the process shuts down."""


def _clock_now() -> float:
    """The script's bus time, s (:func:`pickbus.course.clock.now_s`: 0 until the match starts)."""
    from pickbus.course import clock
    from pickbus.course.session import session

    session()
    return clock.script_now_s()


def get_param(name: str, default: Any = _MISSING) -> Any:
    """The runner's parameter ``name`` (``team``, or one given with ``--param``); ``KeyError``
    when it is missing and no ``default`` is given, as in rospy."""
    p = params()
    key = normalise(name)
    if key in p:
        return p[key]
    if default is _MISSING:
        raise KeyError(name)
    return default


def has_param(name: str) -> bool:
    return normalise(name) in params()


def init_node(name: str, *args: Any, **kwargs: Any) -> None:
    """Keeps the node's name (private topics ``~x`` are ``/<name>/x``); nothing else to do: the
    script's bus session starts with its first ``ArmController`` (or ``Publisher`` / ``Subscriber``)."""
    n = str(name).strip().strip("/")
    if n:
        _node["name"] = "/" + n


def node_name() -> str:
    """The node's resolved name, ``/team_script`` after ``init_node("team_script")``."""
    return _node["name"]


class Duration:
    """A span of time, s (``secs`` + ``nsecs``)."""

    def __init__(self, secs: float = 0, nsecs: int = 0) -> None:
        total = int(round(float(secs) * 1e9)) + int(nsecs)
        self.secs, self.nsecs = divmod(total, 1_000_000_000)

    @classmethod
    def from_sec(cls, s: float) -> "Duration":
        return cls(s)

    def to_sec(self) -> float:
        return self.secs + self.nsecs * 1e-9

    def to_nsec(self) -> int:
        return self.secs * 1_000_000_000 + self.nsecs

    def __add__(self, other: "Duration") -> "Duration":
        return Duration(0, self.to_nsec() + other.to_nsec())

    def __sub__(self, other: "Duration") -> "Duration":
        return Duration(0, self.to_nsec() - other.to_nsec())

    def __lt__(self, other: "Duration") -> bool:
        return self.to_nsec() < other.to_nsec()

    def __le__(self, other: "Duration") -> bool:
        return self.to_nsec() <= other.to_nsec()

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Duration) and self.to_nsec() == other.to_nsec()

    def __hash__(self) -> int:
        return hash(("Duration", self.to_nsec()))

    def __float__(self) -> float:
        return self.to_sec()

    def __repr__(self) -> str:
        return f"rospy.Duration[{self.to_nsec()}]"


class Time(Duration):
    """A point in bus time, s."""

    @classmethod
    def now(cls) -> "Time":
        return cls(_clock_now())

    def __add__(self, other: Duration) -> "Time":
        return Time(0, self.to_nsec() + other.to_nsec())

    def __sub__(self, other: Duration) -> Any:  # Time - Time is a Duration, Time - Duration a Time
        d = self.to_nsec() - other.to_nsec()
        return Time(0, d) if not isinstance(other, Time) else Duration(0, d)

    def __repr__(self) -> str:
        return f"rospy.Time[{self.to_nsec()}]"


def get_time() -> float:
    """Bus time, s."""
    return _clock_now()


def get_rostime() -> Time:
    return Time.now()


def is_shutdown() -> bool:
    return lifecycle.is_shutdown()


def sleep(duration: float | Duration) -> None:
    """Sleep ``duration`` s of bus time (:func:`pickbus.course.clock.sleep`: one bus-clock wait);
    ROSInterruptException when the process shuts down meanwhile."""
    from pickbus.course import clock
    from pickbus.course.session import session

    d = duration.to_sec() if isinstance(duration, Duration) else float(duration)
    session()
    if not lifecycle.is_shutdown():
        clock.sleep(max(0.0, d), lifecycle.is_shutdown)
    if lifecycle.is_shutdown():
        raise ROSInterruptException("rospy shutdown")


class Rate:
    """Loops at ``hz`` of bus time: :meth:`sleep` waits for the next period (no catching up after a
    long iteration, as rospy resets after a jump)."""

    def __init__(self, hz: float) -> None:
        self.period_s = 1.0 / float(hz)
        self._last = _clock_now()

    def sleep(self) -> None:
        now = _clock_now()
        target = self._last + self.period_s
        if target < now:  # behind: no sleep, the next period starts now
            target = now
        elif target - now > self.period_s:  # the clock went back (a new sim): start over
            target = now + self.period_s
        sleep(target - now)
        self._last = target


def spin() -> None:
    """Block until the process shuts down (a bus-clock wait: under lockstep it holds no barrier)."""
    from pickbus.course.session import session

    clock = session().node.clock
    while not lifecycle.is_shutdown() and not clock.closed:
        with clock.cond:
            clock.wait(lifecycle.is_shutdown, timeout_s=1.0, wall_timeout_s=None if clock.lockstep else 1.0)


def _log(level: str, msg: Any, *args: Any) -> None:
    text = str(msg) % args if args else str(msg)
    try:
        t = f"{_clock_now():.3f}"
    except Exception:  # logging before the bus is up must still print
        t = f"{_time.time():.3f}"
    print(f"[{level}] [{t}]: {text}", file=sys.stdout if level in ("INFO", "DEBUG") else sys.stderr, flush=True)


def loginfo(msg: Any, *args: Any, **kwargs: Any) -> None:
    _log("INFO", msg, *args)


def logwarn(msg: Any, *args: Any, **kwargs: Any) -> None:
    _log("WARN", msg, *args)


def logerr(msg: Any, *args: Any, **kwargs: Any) -> None:
    _log("ERROR", msg, *args)


def logdebug(msg: Any, *args: Any, **kwargs: Any) -> None:
    _log("DEBUG", msg, *args)


def logfatal(msg: Any, *args: Any, **kwargs: Any) -> None:
    _log("FATAL", msg, *args)


def on_shutdown(hook: Callable[..., object]) -> None:
    lifecycle.on_shutdown(hook)


def signal_shutdown(reason: str) -> None:
    lifecycle.shutdown(reason)


#: what the stand-in provides (``Publisher`` / ``Subscriber``: :mod:`pickbus.course.topics`)
SUPPORTED = (*(n for n in __all__ if n not in ("unsupported", "SUPPORTED", "node_name")), "Publisher", "Subscriber")


def unsupported(name: str) -> Any:
    """What ``rospy.<name>`` gives when the stand-in lacks it: an error naming the call."""
    if name.startswith("__"):
        raise AttributeError(name)
    raise UnsupportedCall(f"rospy.{name} is not supported by the pickbus course layer (it provides "
                          f"{', '.join(SUPPORTED)}); the script needs a ROS feature pickbus does not emulate")
