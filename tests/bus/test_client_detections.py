"""Client `Detections`: validation of every detection (malformed ones skipped and counted, on a
real bus), frames and predictions, and sightings against live sim + perception processes."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.bus.transforms import matrix_from_pose
from pickbus.client import Arm, Detections, PerceptionError
from pickbus.client.detections import REJECT_REASONS
from pickbus.launch import Stack, load_graph
from pickbus.kin.poses import top_down_pose
from pickbus.v1 import perception_pb2, sim_pb2
from pickbus.world.config import load_world
from tests.unit.test_client_detections import BAD, NAMES, _det

ARM = "blue"
WORLD = load_world()


def test_detections_keep_valid_frames_and_count_the_rest(bus: BusConfig) -> None:
    with Node("perception-fake", bus) as tx, Node("client", bus) as rx:
        det = Detections(rx, ARM, names=NAMES, history=3)
        pub = tx.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=ARM)
        time.sleep(0.3)
        t0 = rx.clock.now()
        for i in range(5):
            msg = perception_pb2.BlockDetections(detections=[_det(xyz=(0.5 + 0.01 * i, 0.1, 0.2254)), *BAD.values()])
            pub.put(msg)
        deadline = time.monotonic() + 10.0
        while rx.counters.snapshot().get("det_frames", 0) < 5 and time.monotonic() < deadline:
            time.sleep(0.01)
        frames = det.frames_since(t0)
        assert len(frames) == 3 and [len(f.blocks) for f in frames] == [1, 1, 1]  # the last 3 (history)
        assert det.collect(3, after_s=t0, timeout_s=5.0) == frames
        assert abs(float(frames[-1].blocks[0].T_base_block[0, 3]) - 0.54) < 1e-9
        assert frames == sorted(frames, key=lambda f: f.stamp_s)
        assert set(det.latest()) == {"static_blue_1"}
        c = rx.counters.snapshot()
        assert c["det_frames"] == 5 and c["det_rejected"] == 25
        assert all(c[f"det_rejected_{r}"] == 5 for r in REJECT_REASONS), c
        assert det.collect(1, after_s=rx.clock.now() + 0.01, timeout_s=0.2) == []  # nothing newer: gives up
        assert det.turntable() is None  # no tracker on this bus


def test_detections_from_the_spotting_pose_match_truth() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cell = "dettest"
    names = ["router", "sim", "kinematics", "perception-blue"]
    env = {n: {"PICKBUS_CELL": cell, "PICKBUS_TEAMS": ARM} for n in names}
    env["sim"].update({"PICKBUS_SEED": "2", "PICKBUS_SPEED": "max"})
    with Stack(endpoint, Path(tempfile.mkdtemp(prefix="pickbus-det-")), load_graph()) as st:
        st.start(names, env)
        with Node("det-test", BusConfig(cell=cell, connect=(endpoint,))) as node:
            assert node.clock.wait_for_sim(90.0)
            arm, det = Arm(node, ARM), Detections(node, ARM)
            plat = WORLD.world_to_base(ARM, [*WORLD.teams[ARM].static_platform_xy, WORLD.platform.top_z])
            arm.move_to_pose(top_down_pose(plat[0] - 0.05, plat[1], plat[2] + 0.45, 0.0))
            node.clock.sleep(0.3)
            det.next_frame(timeout_s=5.0)
            seen = det.latest(max_age_s=0.5)
            truth = node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth).wait_latest(5.0)
            T_base_world = np.linalg.inv(WORLD.T_world_base(ARM))
            mine = {b.block_id: T_base_world @ matrix_from_pose(b.pose) for b in truth.blocks if b.team == ARM}
            assert set(mine) <= set(seen), f"saw {sorted(seen)}, expected {sorted(mine)}"
            for name, T in mine.items():
                assert np.linalg.norm(seen[name].T_base_block[:3, 3] - T[:3, 3]) < 0.01
                assert seen[name].kind == "static"
            frames = det.collect(2, after_s=node.clock.now(), timeout_s=5.0)
            assert len(frames) == 2 and frames[0].stamp_s < frames[1].stamp_s
            assert {b.name for b in frames[-1].blocks} >= set(mine)
            with pytest.raises(PerceptionError) as refused:  # a static block is not on the turntable
                det.predict("static_blue_0", node.clock.now() + 1.0)
            assert refused.value.code == "refused" and refused.value.message
            assert "det_rejected" not in node.counters.snapshot()
