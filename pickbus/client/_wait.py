"""Waiting on a subscriber with a timeout in bus time (and a wall-time guard against a dead sim)."""

from __future__ import annotations

import contextlib
import threading
from typing import Callable, TypeVar

from google.protobuf.message import Message

from pickbus.bus.clock import BusClock
from pickbus.bus.node import Node, Subscriber
from pickbus.errors import BusTimeout
from pickbus.v1 import robot_pb2

M = TypeVar("M", bound=Message)

__all__ = ["wait_for", "result_for"]


def wait_for(node: Node, sub: Subscriber[M], predicate: Callable[[M], bool], timeout_s: float,
             what: str, wall_factor: float = 20.0, wall_min_s: float = 10.0) -> M:
    """The first latest message satisfying ``predicate`` within ``timeout_s`` bus seconds (and, off
    lockstep, a wall guard of ``max(wall_min_s, timeout_s * wall_factor)`` against a dead sim)."""
    got: list[M] = []

    def ok() -> bool:
        m = sub.latest()
        if m is not None and predicate(m):
            got.append(m)
            return True
        return False

    wall = None if node.clock.lockstep else max(wall_min_s, timeout_s * wall_factor)
    if not node.clock.wait(ok, timeout_s=timeout_s, wall_timeout_s=wall, on=(sub.key,)):
        raise BusTimeout(f"{what}: not within {timeout_s} s")
    return got[-1]


def result_for(sub: Subscriber[robot_pb2.CommandResult], book: dict[int, robot_pb2.CommandResult], cid: int,
               timeout_s: float, keep: int = 256,
               lock: threading.Lock | None = None) -> robot_pb2.CommandResult | None:
    """The bridge's answer to command ``cid`` within ``timeout_s`` seconds (wall; bus seconds under
    lockstep), or None.

    Answers to other commands (on other keys they may come in any order) are kept in ``book`` for
    their own callers, the ``keep`` newest at most. Callers on several threads share ``book``
    through ``lock``; each takes what the subscriber queued into the book under it."""
    guard = lock if lock is not None else contextlib.nullcontext()

    def take() -> bool:
        with guard:
            for r in sub.drain():
                book[r.command_id] = r
            while len(book) > keep:
                book.pop(next(iter(book)))
            return cid in book

    clock = sub_clock(sub)
    kw = {"timeout_s": timeout_s} if clock.lockstep else {"wall_timeout_s": timeout_s}
    clock.wait(take, on=(sub.key,), **kw)  # type: ignore[arg-type]
    with guard:
        return book.pop(cid, None)


def sub_clock(sub: Subscriber[M]) -> BusClock:
    """The bus clock of the node ``sub`` belongs to."""
    return sub.node.clock
