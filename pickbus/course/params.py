"""Parameters the runner gives the script (``rospy.get_param``): ``team`` and any ``--param K=V``.

The runner passes them as a JSON object in ``PICKBUS_COURSE_PARAMS``; names are looked up without
a leading ``/`` or ``~`` (the course's launch file sets ``team`` as a global parameter).
"""

from __future__ import annotations

import json
import os
import threading
from typing import Any, Mapping

from pickbus.course import CourseError

__all__ = ["ENV", "params", "set_params", "normalise"]

ENV = "PICKBUS_COURSE_PARAMS"
_lock = threading.Lock()
_params: dict[str, Any] | None = None


def normalise(name: str) -> str:
    """``/team``, ``~team`` and ``team`` are one name."""
    return str(name).lstrip("/~")


def params() -> dict[str, Any]:
    """The parameters (read from the environment the first time)."""
    global _params
    with _lock:
        if _params is None:
            raw = os.environ.get(ENV, "")
            try:
                loaded = json.loads(raw) if raw else {}
            except json.JSONDecodeError as exc:
                raise CourseError(f"{ENV} is not a JSON object: {exc}") from None
            if not isinstance(loaded, dict):
                raise CourseError(f"{ENV} is not a JSON object")
            _params = {normalise(k): v for k, v in loaded.items()}
        return _params


def set_params(values: Mapping[str, Any]) -> None:
    """Replace the parameters (tests, or a script run in-process)."""
    global _params
    with _lock:
        _params = {normalise(k): v for k, v in values.items()}
