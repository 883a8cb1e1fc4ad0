"""The strategy service's pure parts: detections fused by name (median position, kind), the camera
correction recovering a mounting error, the disk model turning blocks with the measured omega,
the hand pose's tilt, the bench's seed ranges and aggregate. Short matches on the real stack:
tests/system/test_strategy.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pickbus.client.detections import Block, Frame
from pickbus.kin.poses import top_down_pose
from pickbus.testing.match_stats import aggregate, parse_seeds
from services.strategy.calibration import CameraCorrection, delta_transform
from services.strategy.geometry import TeamGeometry, hand_pose
from services.strategy.observe import fuse
from services.strategy.turntable import DiskBlock, TurntableModel
from pickbus.world.config import load_world

WORLD = load_world()
GEO = TeamGeometry.from_world(WORLD, "blue")


def _block(name: str, x: float, t_s: float, kind: str = "static") -> Block:
    T = np.eye(4)
    T[:3, 3] = [x, 0.10, 0.2254]
    return Block(name, kind, T, "+z", 0.9, t_s)


def test_fuse_takes_the_median_position_and_kind_by_name() -> None:
    frames = [Frame(1.0, [_block("static_blue_1", 0.50, 1.0)]), Frame(1.1, [_block("static_blue_1", 0.51, 1.1)]),
              Frame(1.2, [_block("static_blue_1", 0.90, 1.2)])]  # the last an outlier frame
    v = fuse(frames)["static_blue_1"]
    assert v.n == 3 and abs(float(v.p[0]) - 0.51) < 1e-9 and v.t_s == 1.2
    # a dynamic block on the stack is where static blocks are, but it is still a dynamic block
    on_stack = [Frame(2.0, [_block("dynamic_4", 0.3, 2.0, kind="static")])]
    assert fuse(on_stack, kind="static") == {} and fuse(on_stack, kind="dynamic")["dynamic_4"].kind == "dynamic"


def test_camera_correction_recovers_a_mounting_error() -> None:
    rng = np.random.default_rng(7)
    p = np.array([0.49, -0.09, 0.2254])
    for _ in range(3):
        theta = np.concatenate([rng.uniform(-0.01, 0.01, 3), np.radians(rng.uniform(-2, 2, 3))])
        D = delta_transform(theta)
        corr = CameraCorrection()
        for h, dx, dy in ((0.14, 0, 0), (0.26, 0, 0), (0.18, 0.06, 0.05), (0.2, -0.05, -0.05)):
            T_bc = GEO.tcp_for_camera_over(p[:2] + [dx, dy], p[2] + 0.0254 + h) @ GEO.T_ee_camera
            p_hat = (T_bc @ np.linalg.inv(D) @ np.linalg.inv(T_bc) @ np.append(p, 1.0))[:3]
            corr.add(p_hat, T_bc, p)
        corr.fit()
        # a block elsewhere (the turntable), seen from another pose, is corrected to within ~1.5 mm
        q = np.array([0.05, -0.75, 0.2254])
        T_bc = GEO.tcp_for_camera_over(q[:2] + [0.03, 0.02], q[2] + 0.3) @ GEO.T_ee_camera
        q_hat = (T_bc @ np.linalg.inv(D) @ np.linalg.inv(T_bc) @ np.append(q, 1.0))[:3]
        assert np.linalg.norm(q_hat - q) > 0.003  # the error is real...
        assert np.linalg.norm(corr.correct(q_hat, T_bc) - q) < 0.0015  # ...and corrected


def test_disk_model_turns_blocks_with_the_measured_omega() -> None:
    m = TurntableModel(centre=np.array([0.0, -0.99, 0.2]))
    m.omega = 0.06
    m.blocks["dynamic_3"] = DiskBlock("dynamic_3", np.array([0.0, -0.75, 0.2254]), 0.1, 10.0)
    pr = m.predict("dynamic_3", 10.0 + math.pi / 2 / 0.06)  # a quarter turn later
    assert pr is not None
    p, yaw = pr
    assert np.allclose(p[:2], [-0.24, -0.99], atol=1e-9) and abs(yaw - (0.1 + math.pi / 2)) < 1e-9
    m.missed("dynamic_3")
    m.missed("dynamic_3")
    assert "dynamic_3" in m.gone and m.predict("dynamic_3", 11.0) is None


def test_hand_pose_tilt_keeps_the_closing_axis_horizontal() -> None:
    T = hand_pose(0.48, -0.09, 0.7, 0.3, 0.44)
    assert abs(T[2, 1]) < 1e-12  # TCP y (closing axis) stays horizontal: an upright block stays between the pads
    assert np.allclose(T[:3, 3], [0.48, -0.09, 0.7])
    wrist = T[:3, 3] - 0.21 * T[:3, 2]
    top = top_down_pose(0.48, -0.09, 0.7, 0.3)
    assert np.linalg.norm(wrist[:2]) < np.linalg.norm((top[:3, 3] - 0.21 * top[:3, 2])[:2])  # leans toward the base


def test_bench_seed_ranges_and_aggregate() -> None:
    assert parse_seeds("1-3,7") == [1, 2, 3, 7]
    with pytest.raises(ValueError):
        parse_seeds("5-2")
    runs = [{"score": 100.0 * s, "static_stacked": 4, "dynamic_stacked": s, "toppled": 0, "seed": s,
             "events": [{"team": "blue", "kind": "stacked", "block": f"static_blue_{i}", "t": 20.0 * (i + 1)}
                        for i in range(4)],
             "strategy_summary": {"blue": {"grasp_failures": 1}}} for s in (1, 2, 3)]
    a = aggregate(runs, 240.0)
    assert a["score_median"] == 200.0 and a["score_min"] == 100.0 and a["dynamic_stacked_median"] == 2.0
    assert a["static4_within_90s"] == 3 and a["t_fourth_static_median_s"] == 80.0 and a["failed_grasps"] == 3
