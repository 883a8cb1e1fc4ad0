"""The arm camera's standing demand for a course script's ``rospy.Subscriber`` (``pickbus.course.camera_demand``):
sent when the match starts (not before: bus time is not sim time then), renewed by the frames
themselves once :data:`STREAM_RENEW_S` of them have come, withdrawn on close. The session is a
stand-in with what the stream uses (the node's publisher and clock, the detections client, the
start hook)."""

from __future__ import annotations

from typing import Any, Callable, cast

from pickbus.bus.node import Node
from pickbus.client.detections import Detections
from pickbus.course.camera_demand import STREAM_RENEW_S, STREAM_WINDOW_S, CameraStream
from pickbus.course.session import CourseSession
from pickbus.v1 import perception_pb2


class _Pub:
    def __init__(self) -> None:
        self.sent: list[perception_pb2.DetectionDemand] = []

    def put(self, m: perception_pb2.DetectionDemand) -> None:
        self.sent.append(m)


class _Clock:
    ns = 0

    def now_ns(self) -> int:
        return self.ns


class _Node:
    service = "strategy-blue"

    def __init__(self) -> None:
        self.pub, self.clock = _Pub(), _Clock()

    def publisher(self, *args: Any, **kwargs: Any) -> _Pub:
        return self.pub

    def subscribe(self, *args: Any, **kwargs: Any) -> None:
        return None


class _Session:
    team = "blue"

    def __init__(self) -> None:
        self.node = _Node()
        self.detections = Detections(cast(Node, self.node), "blue", names=())
        self.later: list[Callable[[], object]] = []

    def on_start(self, action: Callable[[], object]) -> None:
        self.later.append(action)


def test_the_stream_demands_from_the_start_renews_from_its_frames_and_withdraws() -> None:
    s = _Session()
    stream = CameraStream(cast(CourseSession, s))
    sent = s.node.pub.sent
    stream.seen(5_000_000_000)
    assert sent == []                              # before the start: nothing asked, nothing renewed
    s.node.clock.ns = 1_000_000
    for action in s.later:                         # the match starts
        action()
    assert len(sent) == 1 and sent[0].requester == "strategy-blue:stream" and sent[0].frames == 1000
    assert (sent[0].after_ns, sent[0].until_ns) == (1_000_000, 1_000_000 + int(STREAM_WINDOW_S * 1e9))
    renew = 1_000_000 + int(STREAM_RENEW_S * 1e9)
    stream.seen(renew - 1)
    assert len(sent) == 1                          # the window is not used up yet
    s.node.clock.ns = renew
    stream.seen(renew)
    assert len(sent) == 2 and sent[1].after_ns == renew and sent[1].frames == 1000
    stream.close()
    assert len(sent) == 3 and sent[2].frames == 0  # withdrawn
    stream.seen(renew * 10)
    assert len(sent) == 3                          # closed: no renewal
