"""Waiting on a subscriber with a timeout in bus time (and a wall-time guard against a dead sim)."""

from __future__ import annotations

import time
from typing import Callable, TypeVar

from google.protobuf.message import Message

from pickbus.bus.node import Node, Subscriber
from pickbus.errors import BusTimeout

M = TypeVar("M", bound=Message)

__all__ = ["wait_for"]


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
