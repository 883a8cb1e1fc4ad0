"""A loaded machine on demand: CPU-burning processes for the duration of a ``with`` block (the
determinism bench and the lockstep tests play a match beside them)."""

from __future__ import annotations

import multiprocessing
from typing import Any

__all__ = ["burners"]


def _spin(stop: Any) -> None:
    x = 0
    while not stop.is_set():
        for _ in range(100_000):
            x += 1


class burners:
    """``n`` busy-looping processes (default two) for the duration of a ``with`` block."""

    def __init__(self, n: int = 2) -> None:
        self.n = n
        self._stop = multiprocessing.Event()
        self._procs: list[multiprocessing.Process] = []

    def __enter__(self) -> "burners":
        self._procs = [multiprocessing.Process(target=_spin, args=(self._stop,), daemon=True) for _ in range(self.n)]
        for p in self._procs:
            p.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        for p in self._procs:
            p.join(timeout=5.0)
            if p.is_alive():
                p.kill()
