"""``pickbus.testing.alive``: the tests' waits for services to come or go, on their liveliness
tokens (a real router; real nodes declare and drop their tokens)."""

from __future__ import annotations

from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.testing.alive import AliveWatch, wait_alive


def test_a_watch_sees_services_come_and_go_and_a_wait_ends_at_its_timeout(bus: BusConfig) -> None:
    with Node("watcher", bus, clock=False) as watcher:
        a, b = Node("svc-a", bus, clock=False), Node("svc-b", bus, clock=False)
        try:
            assert {"svc-a", "svc-b"} <= set(wait_alive(watcher, {"svc-a", "svc-b"}, timeout_s=30.0))
            with AliveWatch(watcher) as watch:
                assert {"svc-a", "svc-b"} <= set(watch.wait({"svc-a", "svc-b"}, timeout_s=30.0))  # its history
                a.close()
                live = watch.wait({"svc-a"}, present=False, timeout_s=30.0)
                assert "svc-a" not in live and "svc-b" in live, live
                # a service that never comes: the wait ends at its timeout with what is alive
                live = watch.wait({"svc-b", "never"}, timeout_s=0.5)
                assert "never" not in live and "svc-b" in live, live
                c = Node("svc-a", bus, clock=False)   # back
                try:
                    assert "svc-a" in watch.wait({"svc-a"}, timeout_s=30.0)
                finally:
                    c.close()
        finally:
            a.close()
            b.close()
