"""Client `Detections` without a bus: every kind of malformed detection is rejected with its reason
(:func:`pickbus.client.detections.validate`). On a real bus and against live sim + perception
processes: tests/bus/test_client_detections.py (which takes the detections built here)."""

from __future__ import annotations

import math

from pickbus.client.detections import REJECT_REASONS, validate
from pickbus.v1 import perception_pb2
from pickbus.world.config import load_world

WORLD = load_world()
NAMES = frozenset(s.name for s in WORLD.block_specs)


def _det(name: str = "static_blue_1", xyz: tuple[float, float, float] = (0.5, 0.1, 0.2254),
         q: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
         conf: float = 0.9) -> perception_pb2.BlockDetection:
    d = perception_pb2.BlockDetection(block_id=name, confidence=conf, kind=perception_pb2.STATIC, up_face="+z",
                                      image_stamp_ns=1_000_000_000)
    d.pose.position.x, d.pose.position.y, d.pose.position.z = xyz
    d.pose.orientation.x, d.pose.orientation.y, d.pose.orientation.z, d.pose.orientation.w = q
    return d


BAD = {
    "name": _det(name="static_green_9"),
    "not_finite": _det(xyz=(math.nan, 0.0, 0.2)),
    "quaternion": _det(q=(0.0, 0.0, 0.0, 0.0)),
    "out_of_cell": _det(xyz=(5.0, 0.0, 0.2)),
    "confidence": _det(conf=1.5),
}


def test_malformed_detections_are_rejected_with_a_reason() -> None:
    ok, why = validate(_det(), NAMES)
    assert ok is not None and why == "" and ok.kind == "static" and ok.stamp_s == 1.0
    assert set(BAD) == set(REJECT_REASONS)
    for reason, d in BAD.items():
        b, why = validate(d, NAMES)
        assert b is None and why == reason, (reason, why)
    inf = _det()
    inf.pose.orientation.w = math.inf
    assert validate(inf, NAMES)[1] == "not_finite"
