"""Realtime pacing (``pickbus sim --pace perception``, :class:`bridge.sim.pacing.PerceptionPacer`),
over a real router: a frame waits for the detections of the previous one, and a stop cuts the wait
short (``interrupt``, counted ``pace_interrupts``) and pauses pacing until detections come again:
a brake never waits behind a camera frame, as when a cut link takes perception and the strategy
away together.
"""

from __future__ import annotations

import threading
import time
from typing import Any

from bridge.sim.pacing import PerceptionPacer
from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.v1 import perception_pb2

TEAM = "blue"
LONG_S = 30.0  #: the pace timeout: a wait that ends well before it ended for another reason


def _detections(pub: Any, stamp_ns: int) -> None:
    """Perception's detections of the frame stamped ``stamp_ns``."""
    msg = perception_pb2.BlockDetections()
    msg.header.stamp_ns = stamp_ns
    pub.put(msg)


def _pacer(bus: BusConfig) -> tuple[Node, Node, PerceptionPacer]:
    sim, perception = Node("sim", bus), Node("perception-blue", bus)
    pacer = PerceptionPacer(sim, (TEAM,), timeout_s=LONG_S)
    pub = perception.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=TEAM)
    # pacing starts with a team's first detections (of frame 1): waited for on the pacer itself (another
    # subscriber of the sim's node may see them first: beside CPU burners, before_frame then found the
    # team not yet paced)
    pacer.frame_sent(TEAM, 1)
    while not pacer.wait_pacing(TEAM, 0.2):
        _detections(pub, 1)
    return sim, perception, pacer


def _wait_in_thread(pacer: PerceptionPacer, stop: threading.Event) -> tuple[threading.Thread, list[bool]]:
    """``before_frame`` on a thread, returned once it waits (``pace_waits`` is counted under the
    pacer's lock, in the same hold as the wait begins)."""
    waited: list[bool] = []
    t = threading.Thread(target=lambda: waited.append(pacer.before_frame(TEAM, stop)), daemon=True)
    before = pacer.node.counters.get("pace_waits")
    t.start()
    while pacer.node.counters.get("pace_waits") == before and t.is_alive():
        t.join(0.01)
    return t, waited


def test_a_stop_lets_the_held_frame_go(bus: BusConfig) -> None:
    sim, perception, pacer = _pacer(bus)
    try:
        pacer.frame_sent(TEAM, 2)   # frame 2 out, its detections never come
        t, waited = _wait_in_thread(pacer, threading.Event())
        assert t.is_alive(), "the next frame did not wait for the previous frame's detections"
        pacer.interrupt()
        t.join(LONG_S / 2)
        assert not t.is_alive(), "a stop did not cut the pace wait short"
        assert waited == [True]
        assert sim.counters.get("pace_interrupts") == 1
        assert sim.counters.get("pace_timeouts") == 0
    finally:
        sim.close()
        perception.close()


def test_a_stop_pauses_pacing_until_detections_and_does_not_release_a_later_wait(bus: BusConfig) -> None:
    sim, perception, pacer = _pacer(bus)
    try:
        pub = perception.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=TEAM)
        pacer.interrupt()   # a stop: pacing pauses (a cut link holds every detection)
        pacer.frame_sent(TEAM, 2)
        assert pacer.before_frame(TEAM, threading.Event()) is False, "pacing went on after a stop"
        # detections come again (of frame 2): pacing resumes, and the old stop releases no later wait
        assert not pacer.pacing(TEAM)
        _detections(pub, 2)
        while not pacer.pacing(TEAM):
            time.sleep(0.01)
        pacer.frame_sent(TEAM, 3)
        t, _ = _wait_in_thread(pacer, threading.Event())
        t.join(0.5)
        assert t.is_alive(), "a stop from before the wait released it"
        _detections(pub, 3)
        t.join(LONG_S / 2)
        assert not t.is_alive(), "frame 3's detections did not end the wait"
        assert sim.counters.get("pace_interrupts") == 0
    finally:
        sim.close()
        perception.close()
