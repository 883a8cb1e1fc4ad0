"""Referee scoring rules: value x altitude for blocks on the goal platform or on blocks on it, as
`pickbus referee` processes on the bus apply them and on real physics (a block held on the stack).
The rules on given poses: tests/unit/test_referee.py (whose poses and platform are used here)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from services.referee.scoring import BlockPose, score_stack
from tests.unit.test_referee import EDGE, GOAL, TOP, _T


def test_referee_process_reports_a_toppled_stack_and_the_final_score(router: str) -> None:
    """`pickbus referee` on the bus: a 3-block stack scores; when two blocks fall off it publishes a
    "toppled" event and the score drops; at the match end the final score is flagged."""
    import sys

    from pickbus.bus import keys
    from pickbus.bus.config import BusConfig
    from pickbus.bus.node import Node
    from pickbus.bus.transforms import pose_from_matrix, pose_from_pq
    from pickbus.v1 import match_pb2, perception_pb2, sim_pb2
    from pickbus.testing.procs import proc_env, start_proc

    bus = BusConfig(cell="reftopple", connect=(router,))
    ref = start_proc("referee", [sys.executable, "-m", "pickbus.cli.main", "referee", "--duration", "6",
                                 "--teams", "blue"], env=proc_env(bus))
    try:
        with Node("truth-source", bus) as node:
            truth = node.publisher(keys.SIM_TRUTH, sim_pb2.SimTruth)
            events = node.subscribe(keys.MATCH_EVENTS, match_pb2.MatchEvent, queue_size=64)
            scores = node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=64)
            edge = EDGE

            def world(t: float, fallen: bool) -> sim_pb2.SimTruth:
                m = sim_pb2.SimTruth()
                m.header.stamp_ns = int(t * 1e9)
                f = m.fixtures.add(name="blue/goal", pose=pose_from_pq(GOAL, (0.0, 0.0, 0.0, 1.0)))
                f.size.x = f.size.y = 0.25
                for i in range(3):
                    z = TOP + edge / 2 + i * edge
                    if fallen and i > 0:  # two blocks on the floor beside the platform
                        T = _T(GOAL[0] + 0.3 + 0.1 * i, GOAL[1], edge / 2, tilt=np.pi / 2)
                    else:
                        T = _T(GOAL[0], GOAL[1], z)
                    m.blocks.add(block_id=f"static_blue_{i}", kind=perception_pb2.STATIC, team="blue",
                                 pose=pose_from_matrix(T))
                return m

            deadline = time.monotonic() + 60.0
            t = 0.01  # a stamp of 0 would be stamped on put with the bus (wall) clock
            seen: list[match_pb2.MatchEvent] = []
            got: list[match_pb2.MatchScore] = []
            while time.monotonic() < deadline and not got:  # the referee is up (a loaded machine starts it late)
                truth.put(world(t, fallen=False))
                time.sleep(0.05)
                got += scores.drain()
            first_fallen_ns = 0
            while time.monotonic() < deadline and not any(s.final for s in got):
                truth.put(world(t, fallen=t >= 3.0))
                if t >= 3.0 and not first_fallen_ns:
                    first_fallen_ns = int(t * 1e9)
                t += 0.1
                time.sleep(0.02)
                seen += events.drain()
                got += scores.drain()
            seen += events.drain()
            kinds = [e.kind for e in seen]
            assert kinds.count("stacked") == 3
            assert "toppled" in kinds, kinds
            # an event carries the time of the truth it was seen in, whenever the referee handled it
            # (under lockstep a truth calls for no barrier step: it is scored at the next one)
            toppled = next(e for e in seen if e.kind == "toppled")
            assert toppled.header.stamp_ns == first_fallen_ns
            before = [s.teams[0].score for s in got if s.match_time_s < 3.0 and s.teams]
            final = [s for s in got if s.final]
            assert before and max(before) == pytest.approx(10 * (25.4 + 76.2 + 127.0), rel=1e-3)
            assert final and final[0].teams[0].score == pytest.approx(10 * 25.4, rel=1e-3)
            assert final[0].teams[0].static_stacked == 1
    finally:
        assert ref.stop() == 0


# -- only released blocks count --------------------------------------------------------------------


def test_a_block_held_on_the_stack_at_the_end_is_excluded_and_counts_once_released() -> None:
    """Real physics: two blocks stacked on the goal, a third held by the fingers resting on them.
    The sim's contacts name the fingers on the held block, so the final count excludes it; once the
    hand opens and lifts clear the same block counts."""
    import math

    from bridge.sim.physics import SimCell
    from services.referee.scoring import released_only
    from services.strategy.geometry import TeamGeometry, hand_pose
    from pickbus.testing.sim_motion import SimMotion, build_stack, hold_block
    from pickbus.world.config import load_world

    world = load_world()
    team = "blue"
    names = ["static_blue_0", "static_blue_1", "static_blue_2"]
    cell = SimCell(world, seed=0, teams=(team,), camera=False)
    try:
        geo = TeamGeometry.from_world(world, team)
        site = geo.stack_site()
        build_stack(cell, world, team, names[:2], site, [0.0, 0.0], [np.zeros(2), np.zeros(2)])
        motion = SimMotion(cell, world, team)
        e = world.blocks.edge
        yaw = math.atan2(float(site[1]), float(site[0]))
        T = hand_pose(float(site[0]), float(site[1]), float(site[2]) + 2.5 * e + 0.0008, yaw)
        assert hold_block(motion, world, names[2], T, np.eye(3))
        motion.step(int(0.5 / cell.timestep))

        def final_count() -> tuple[list[str], list[str]]:
            ids = {world.block(b.block_id).name: b for b in cell.truth()}
            poses = [BlockPose(n, 10, b.T_world_block) for n, b in ids.items()]
            goal = cell.layout.platforms[f"{team}/goal"]
            stack = score_stack(poses, np.asarray(goal.centre), goal.size, e)
            touching = {world.block(b).name: v for b, v in cell.robot_contacts().items()}
            counted, excluded = released_only(stack, touching)
            return [s.block_id for s in counted], [x.block_id for x in excluded]

        counted, excluded = final_count()
        assert excluded == [names[2]], (counted, excluded, cell.robot_contacts())
        assert sorted(counted) == names[:2]
        assert any("finger" in b for b in cell.robot_contacts()[world.block_specs[6].block_id])
        motion.open()
        up = T.copy()
        up[2, 3] += 0.10
        motion.line(up, velocity_scale=0.3, max_speed=0.05)
        motion.step(int(0.5 / cell.timestep))
        counted, excluded = final_count()
        assert excluded == [] and sorted(counted) == names, (counted, excluded)
    finally:
        cell.close()


def test_referee_process_excludes_a_block_touching_a_robot_at_the_final_time(router: str) -> None:
    """`pickbus referee`: a 2-block stack whose top block the truth says touches blue's fingers; the
    final score counts only the bottom block and lists the top one as excluded with the reason."""
    import sys

    from pickbus.bus import keys
    from pickbus.bus.config import BusConfig
    from pickbus.bus.node import Node
    from pickbus.bus.transforms import pose_from_matrix, pose_from_pq
    from pickbus.v1 import match_pb2, perception_pb2, sim_pb2
    from pickbus.testing.procs import proc_env, start_proc

    bus = BusConfig(cell="refexcl", connect=(router,))
    ref = start_proc("referee", [sys.executable, "-m", "pickbus.cli.main", "referee", "--duration", "2",
                                 "--teams", "blue"], env=proc_env(bus))
    try:
        with Node("truth-source", bus) as node:
            truth = node.publisher(keys.SIM_TRUTH, sim_pb2.SimTruth)
            scores = node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=64)

            def world(t: float) -> sim_pb2.SimTruth:
                m = sim_pb2.SimTruth()
                m.header.stamp_ns = int(t * 1e9)
                f = m.fixtures.add(name="blue/goal", pose=pose_from_pq(GOAL, (0.0, 0.0, 0.0, 1.0)))
                f.size.x = f.size.y = 0.25
                for i in range(2):
                    b = m.blocks.add(block_id=f"static_blue_{i}", kind=perception_pb2.STATIC, team="blue",
                                     pose=pose_from_matrix(_T(GOAL[0], GOAL[1], TOP + EDGE / 2 + i * EDGE)))
                    if i == 1:
                        b.touching.extend(["blue/left_finger", "blue/right_finger"])
                return m

            deadline = time.monotonic() + 60.0
            t = 0.01  # a stamp of 0 would be stamped on put with the bus (wall) clock
            got: list[match_pb2.MatchScore] = []
            while time.monotonic() < deadline and not got:  # the referee is up (a loaded machine starts it late)
                truth.put(world(t))
                time.sleep(0.05)
                got += scores.drain()
            while time.monotonic() < deadline and not any(s.final for s in got):
                truth.put(world(t))
                t += 0.1
                time.sleep(0.02)
                got += scores.drain()
            live = [s for s in got if not s.final and s.teams]
            final = [s for s in got if s.final]
            assert live and live[-1].teams[0].score == pytest.approx(10 * (25.4 + 76.2), rel=1e-3)
            assert final, "no final score"
            ts = final[0].teams[0]
            assert ts.score == pytest.approx(10 * 25.4, rel=1e-3) and ts.static_stacked == 1
            assert [x.block_id for x in ts.excluded] == ["static_blue_1"]
            assert "blue/left_finger" in ts.excluded[0].reason
            assert ts.excluded[0].altitude_mm == pytest.approx(76.2, abs=0.1)
    finally:
        assert ref.stop() == 0
