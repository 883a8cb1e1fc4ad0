"""The ordered sender (pickbus.bus.sender): puts leave in the order given, from its own thread,
with back-pressure instead of drops, and a flush or close waits until all are on the wire."""

from __future__ import annotations

import threading
import time
from typing import Iterator

import pytest
import zenoh

from pickbus.bus.sender import OrderedSender


@pytest.fixture()
def session() -> Iterator[zenoh.Session]:
    conf = zenoh.Config()
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", "[]")
    s = zenoh.open(conf)
    yield s
    s.close()


def test_puts_arrive_in_order_across_publishers_after_a_flush(session: zenoh.Session) -> None:
    got: list[tuple[str, int]] = []
    lock = threading.Lock()

    def on(sample: zenoh.Sample) -> None:
        with lock:
            got.append((str(sample.key_expr), int(sample.payload.to_bytes())))

    sub = session.declare_subscriber("t/**", on)
    pubs = [session.declare_publisher(f"t/{k}") for k in ("a", "b", "c")]
    sender = OrderedSender("test", max_queued=16)   # small: the loop below outruns it and must wait
    sent = [(f"t/{'abc'[i % 3]}", i) for i in range(3000)]
    for key, i in sent:
        sender.put(pubs["abc".index(key[-1])], str(i).encode())
    assert sender.flush(10.0)
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline:
        with lock:
            if len(got) >= len(sent):
                break
        time.sleep(0.01)
    assert got == sent, "every put, none dropped, in the order given"
    assert sender.sent == len(sent) and sender.errors == 0
    assert sender.waits > 0, "a full queue made the caller wait (back-pressure, not a drop)"
    sender.close()
    sub.undeclare()


def test_a_put_after_close_goes_straight_out(session: zenoh.Session) -> None:
    got: list[bytes] = []
    sub = session.declare_subscriber("u/x", lambda s: got.append(s.payload.to_bytes()))
    pub = session.declare_publisher("u/x")
    sender = OrderedSender("test")
    sender.put(pub, b"1")
    sender.close()
    sender.put(pub, b"2")   # the node is closing: no thread any more, the sample still goes out
    deadline = time.monotonic() + 5.0
    while len(got) < 2 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert got == [b"1", b"2"]
    sub.undeclare()
