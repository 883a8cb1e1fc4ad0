"""The embedded router: eclipse-zenoh in router mode, the single-machine default.

``pickbus router`` runs it as a process; :class:`Router` runs it in-process (tests, benchmarks).
"""

from __future__ import annotations

import zenoh

from pickbus.bus.config import BusConfig
from pickbus.errors import BusError

__all__ = ["Router"]


class Router:
    """An in-process Zenoh router listening on ``endpoints`` (context manager)."""

    def __init__(self, endpoints: tuple[str, ...]) -> None:
        cfg = BusConfig(mode="router", listen=endpoints, connect=endpoints)
        self.endpoints = endpoints
        try:
            self._session = zenoh.open(zenoh.Config.from_json5(cfg.zenoh_json()))
        except Exception as exc:
            raise BusError(f"cannot start the router on {', '.join(endpoints)}: {exc}") from exc

    def close(self) -> None:
        self._session.close()

    def __enter__(self) -> "Router":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
