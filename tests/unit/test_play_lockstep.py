"""How ``pickbus play --lockstep`` times a recorded message (services/recorder/play_lockstep.py)."""

from __future__ import annotations

from pickbus.v1 import camera_pb2, common_pb2
from services.recorder.play_lockstep import MAX_AHEAD_NS, header_stamp_ns, tick_for

S = 1_000_000_000


def test_a_message_is_timed_by_its_log_time_or_a_slightly_later_stamp() -> None:
    assert tick_for(5 * S, 0) == 5 * S                       # no header: the recorder's bus time
    assert tick_for(5 * S, 5 * S - 3) == 5 * S               # logged after it was stamped
    assert tick_for(5 * S, 5 * S + 2_000_000) == 5 * S + 2_000_000   # a lagging recorder clock: the stamp
    # a status stamped in wall time before sim time started: another clock, bus time stays the log's
    assert tick_for(0, 1_798_176_520_869_943_708) == 0
    assert tick_for(5 * S, 5 * S + MAX_AHEAD_NS + 1) == 5 * S


def test_the_header_stamp_is_read_from_the_recorded_bytes() -> None:
    img = camera_pb2.CameraImage(header=common_pb2.Header(stamp_ns=1_234_000_000), width=2)
    name = img.DESCRIPTOR.full_name
    assert header_stamp_ns(name, img.SerializeToString()) == 1_234_000_000
    assert header_stamp_ns(name, b"\xff\xff not protobuf") == 0
    assert header_stamp_ns("pickbus.v1.Pose", img.SerializeToString()) == 0   # a type without a header
