"""Thread-safe named counters (received, dropped, decode_error, refused, ...)."""

from __future__ import annotations

import threading

from pickbus.v1 import common_pb2

__all__ = ["Counters"]


class Counters:
    """A bag of monotonically increasing counters, safe to bump from Zenoh callback threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._values: dict[str, int] = {}

    def inc(self, name: str, n: int = 1) -> None:
        with self._lock:
            self._values[name] = self._values.get(name, 0) + n

    def get(self, name: str) -> int:
        with self._lock:
            return self._values.get(name, 0)

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._values)

    def to_proto(self) -> list[common_pb2.Counter]:
        return [common_pb2.Counter(name=k, value=v) for k, v in sorted(self.snapshot().items())]
