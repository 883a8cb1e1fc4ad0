"""Waiting on a subscriber with a timeout in bus time (and a wall-time guard against a dead sim)."""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Callable, TypeVar

from google.protobuf.message import Message

from pickbus.bus.node import Node, Subscriber
from pickbus.errors import BusTimeout
from pickbus.v1 import robot_pb2

M = TypeVar("M", bound=Message)

__all__ = ["wait_for", "result_for"]


def wait_for(node: Node, sub: Subscriber[M], predicate: Callable[[M], bool], timeout_s: float,
             what: str, wall_factor: float = 20.0, wall_min_s: float = 10.0) -> M:
    """The first latest message satisfying ``predicate`` within ``timeout_s`` bus seconds."""
    t_end = node.clock.now() + timeout_s
    wall_end = time.monotonic() + max(wall_min_s, timeout_s * wall_factor)
    while True:
        m = sub.latest()
        if m is not None and predicate(m):
            return m
        if node.clock.now() > t_end or time.monotonic() > wall_end:
            raise BusTimeout(f"{what}: not within {timeout_s} s")
        try:
            sub.wait_latest(0.02, predicate)
        except BusTimeout:
            pass


def result_for(sub: Subscriber[robot_pb2.CommandResult], book: dict[int, robot_pb2.CommandResult], cid: int,
               timeout_s: float, keep: int = 256,
               lock: threading.Lock | None = None) -> robot_pb2.CommandResult | None:
    """The bridge's answer to command ``cid`` within ``timeout_s`` wall seconds, or None.

    Answers to other commands (on other keys they may come in any order) are kept in ``book`` for
    their own callers, the ``keep`` newest at most. Callers on several threads share ``book``
    through ``lock``: each holds it only for one short receive (at most 20 ms), so an answer one
    thread takes off the subscriber is in the book for its owner at once."""
    guard = lock if lock is not None else contextlib.nullcontext()
    end = time.monotonic() + timeout_s
    while True:
        with guard:
            if cid in book:
                return book.pop(cid)
            left = end - time.monotonic()
            if left <= 0:
                return book.pop(cid, None)
            try:
                r = sub.recv(timeout_s=min(0.02, max(0.001, left)) if lock is not None else max(0.01, left))
            except BusTimeout:
                if lock is None:
                    return book.pop(cid, None)
                continue
            book[r.command_id] = r
            while len(book) > keep:
                book.pop(next(iter(book)))
