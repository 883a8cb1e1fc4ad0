"""A tall stack placed, released and left the way the strategy does it still stands (real physics).

The mechanism behind the toppled 10-high stacks (``make demo`` on seed 0, the bench's seed 6): at
the edge of the workspace the arm lifts only ~3 cm after the release, so the open fingertips are
still a few mm below the released block's top face, straddling it; the 12 cm horizontal move
toward the base then sweeps the far finger into the block whenever the closing axis is not
perpendicular to that move (the top block's faces, which every placed block lines up with, are
at any yaw), and the friction of the pad drags the top blocks and the stack over. The retreat now
slides along the pad planes until the fingers are off the block before it moves toward the base.

The strategy's own routine (``place_block``: waypoint, guarded descent, slow release, retreat) runs
on :class:`pickbus.testing.sim_motion.SimMotion`, i.e. the strategy's IK, straight-line planning
and force / lag guard on an in-process sim cell whose stack is built directly.
"""

from __future__ import annotations

import math
from typing import Iterator

import numpy as np
import pytest

from bridge.sim.physics import SimCell
from services.strategy.geometry import TeamGeometry, hand_pose
from services.strategy.stacking import HeldBlock, PlacedBlock, StackModel, place_block, place_tilt
from pickbus.testing.sim_motion import SimMotion, block_pose_base, build_stack, hold_block
from pickbus.world.config import load_world

WORLD = load_world()
TEAM = "blue"
NAMES = [f"static_{TEAM}_{i}" for i in range(4)] + [f"dynamic_{i}" for i in range(8)]


@pytest.fixture
def cell() -> Iterator[SimCell]:
    c = SimCell(WORLD, seed=0, teams=(TEAM,), camera=False)
    try:
        yield c
    finally:
        c.close()


def _stack_of(cell: SimCell, n: int, face_yaw: float, rng: np.random.Generator) -> tuple[StackModel, TeamGeometry]:
    """``n`` blocks on the stack site with faces at ``face_yaw`` (+-1.5 deg) and +-2 mm offsets, and
    the strategy's model of it (as measured)."""
    geo = TeamGeometry.from_world(WORLD, TEAM)
    site = geo.stack_site()
    yaws = list(face_yaw + rng.uniform(-0.025, 0.025, n))
    build_stack(cell, WORLD, TEAM, NAMES[:n], site, yaws, [rng.uniform(-0.002, 0.002, 2) for _ in range(n)])
    stack = StackModel(site=site, goal_top_z=float(site[2]), goal_measured=True)
    for name, yaw in zip(NAMES[:n], yaws):
        T = block_pose_base(cell, WORLD, TEAM, name)
        stack.blocks.append(PlacedBlock(name, "static", T[:2, 3].copy(), float(T[2, 3]) + 0.5 * geo.edge, yaw))
    return stack, geo


@pytest.mark.parametrize("n_below, face_deg", [(9, 30.0), (9, 45.0), (10, 20.0)])
def test_tall_stack_stands_after_release_and_retreat(cell: SimCell, n_below: int, face_deg: float) -> None:
    """The 10th (11th) block on a 9 (10) high stack whose faces are ``face_deg`` off the line to the
    base: placed, released, retreated; 2 s later every block is where it was, upright, and the hand
    touched no block once its fingers had opened."""
    rng = np.random.default_rng(n_below * 100 + int(face_deg))
    e = WORLD.blocks.edge
    site = TeamGeometry.from_world(WORLD, TEAM).stack_site()[:2]
    radial = math.atan2(float(site[1]), float(site[0]))
    face = radial + math.radians(face_deg)
    stack, geo = _stack_of(cell, n_below, face, rng)
    motion = SimMotion(cell, WORLD, TEAM)
    tilt = place_tilt(motion, geo, stack)
    assert tilt is not None, "the arm should reach above this stack"
    yaw = radial if tilt else face  # a tilted hand points its finger axis away from the base
    xy = stack.target_xy()
    T0 = hand_pose(float(xy[0]) - 0.14, float(xy[1]), stack.top_z() + 0.5 * e + 0.10, yaw, tilt)
    c, s = math.cos(yaw), math.sin(yaw)
    assert hold_block(motion, WORLD, NAMES[n_below], T0, np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]))
    held = HeldBlock(NAMES[n_below], "dynamic", np.zeros(3), centred=True, z_known=True, tilt=tilt)

    r = place_block(motion, geo, stack, held)
    assert r.ok and r.contact, r
    motion.label = "after"
    motion.sleep(2.0)

    for i, name in enumerate(NAMES[:n_below + 1]):
        T = block_pose_base(cell, WORLD, TEAM, name)
        z_expected = stack.goal_top_z + (i + 0.5) * e
        assert abs(float(T[2, 3]) - z_expected) < 0.006, f"{name} (level {i + 1}) at z {T[2, 3]:.3f}: the stack fell"
        off = float(np.linalg.norm(T[:2, 3] - site))
        assert off < 0.012, f"{name} (level {i + 1}) moved {off:.3f} m off the axis"
        assert float(T[2, 2]) > 0.995, f"{name} (level {i + 1}) tilted"
    # once released (fingers open past the block) the hand never touched a block again
    after_release = [c_ for c_ in motion.contacts if c_.width_m > e + 0.008 and c_.force_n > 0.05]
    assert not after_release, f"{len(after_release)} contacts after the release, first {after_release[0]}"
