"""Structured logs: one JSON object per line on stderr (``--log-format text`` for humans).

Every record carries ``ts`` (wall, ISO 8601), ``level``, ``service``, ``pid`` (the process: a
restarted or swapped service's lines are told apart from its predecessor's in one log file), ``msg``
and any keyword fields passed through ``extra={"fields": {...}}`` or :func:`kv`.
"""

from __future__ import annotations

import json
import logging
import os
import sys
import time
from typing import Any, Mapping

__all__ = ["setup_logging", "kv", "get_logger", "RateLimitedLog"]


class _JsonFormatter(logging.Formatter):
    def __init__(self, service: str) -> None:
        super().__init__()
        self.service = service

    def format(self, record: logging.LogRecord) -> str:
        out: dict[str, Any] = {
            "ts": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created))
            + f".{int(record.msecs):03d}Z",
            "level": record.levelname.lower(),
            "service": self.service,
            "pid": record.process,
            "logger": record.name,
            "msg": record.getMessage(),
        }
        fields = getattr(record, "fields", None)
        if isinstance(fields, Mapping):
            out.update(fields)
        if record.exc_info:
            out["exc"] = self.formatException(record.exc_info)
        return json.dumps(out, default=str)


class _TextFormatter(logging.Formatter):
    def __init__(self, service: str) -> None:
        super().__init__("%(asctime)s %(levelname).1s " + service + " %(name)s: %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        base = super().format(record)
        fields = getattr(record, "fields", None)
        if isinstance(fields, Mapping) and fields:
            base += " " + " ".join(f"{k}={v}" for k, v in fields.items())
        return base


def setup_logging(service: str, level: str | None = None, fmt: str | None = None) -> None:
    """Configure the root logger for a service process. Env: PICKBUS_LOG_LEVEL, PICKBUS_LOG_FORMAT."""
    level = (level or os.environ.get("PICKBUS_LOG_LEVEL", "info")).upper()
    fmt = fmt or os.environ.get("PICKBUS_LOG_FORMAT", "json")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_JsonFormatter(service) if fmt == "json" else _TextFormatter(service))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level)


def kv(**fields: Any) -> dict[str, Any]:
    """``log.info("msg", extra=kv(key=value))``: attach structured fields to a record."""
    return {"fields": fields}


def get_logger(name: str) -> logging.Logger:
    return logging.getLogger(name)


class RateLimitedLog:
    """Logs at most one record per ``period_s`` per key (wall time); counts the suppressed ones."""

    def __init__(self, logger: logging.Logger, period_s: float = 1.0) -> None:
        self._log = logger
        self._period = period_s
        self._last: dict[str, float] = {}
        self._suppressed: dict[str, int] = {}

    def warning(self, rate_key: str, msg: str, /, **fields: Any) -> None:
        now = time.monotonic()
        if now - self._last.get(rate_key, -1e9) >= self._period:
            n = self._suppressed.pop(rate_key, 0)
            if n:
                fields["suppressed"] = n
            self._last[rate_key] = now
            self._log.warning(msg, extra=kv(**fields))
        else:
            self._suppressed[rate_key] = self._suppressed.get(rate_key, 0) + 1
