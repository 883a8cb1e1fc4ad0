"""The launcher's latch: the last sample of latched keys, kept while their publisher is gone.

A latched key (MATCH_START, STRATEGY_STATE) is republished once a second by its publisher, so a
late subscriber has it within a second, but only while that publisher runs. A strategy's successor
starts after its predecessor is gone (a crash, or a swap that stops the old one first), so the
launcher, which outlives both, keeps the last sample of each such key and answers a Zenoh ``get``
on it (a one-key storage): ``session.get("pickbus/<cell>/strategy/blue/state")`` has the last
StrategyState even while no strategy runs. The payload and encoding are the publisher's, unchanged.
"""

from __future__ import annotations

import threading
from typing import Any

import zenoh

from pickbus.bus import keys
from pickbus.bus.node import Node

__all__ = ["Latch", "LATCHED"]

#: Key rows the launcher keeps (``{arm}`` rows for every arm).
LATCHED = (keys.STRATEGY_STATE, keys.MATCH_START)


class Latch:
    """Keeps the last sample of each key of ``LATCHED`` on ``node``'s cell and answers gets on them."""

    def __init__(self, node: Node) -> None:
        self._lock = threading.Lock()
        self._last: dict[str, tuple[bytes, str]] = {}
        self._decl: list[Any] = []
        for spec in LATCHED:
            expr = spec.expr(node.cell, "*") if "{arm}" in spec.template else spec.expr(node.cell)
            self._decl.append(node.session.declare_subscriber(expr, self._on_sample))
            self._decl.append(node.session.declare_queryable(expr, self._on_query))

    def _on_sample(self, s: zenoh.Sample) -> None:
        if s.kind != zenoh.SampleKind.PUT:
            return
        with self._lock:
            self._last[str(s.key_expr)] = (s.payload.to_bytes(), str(s.encoding))

    def _on_query(self, q: zenoh.Query) -> None:
        with self._lock:
            hits = [(k, v) for k, v in self._last.items() if q.key_expr.intersects(zenoh.KeyExpr(k))]
        for k, (payload, enc) in hits:
            q.reply(k, payload, encoding=zenoh.Encoding(enc))

    def close(self) -> None:
        for d in self._decl:
            try:
                d.undeclare()
            except Exception:  # a closed session: nothing left to undeclare
                pass
