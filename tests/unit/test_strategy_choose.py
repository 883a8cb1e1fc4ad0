"""The predictive policy's choice of the next interception: two blocks close together on the disk
are both taken when the one that leaves the reach first goes first (a look two interceptions
ahead), where the soonest-start choice would send the other round the disk again; and the choice
is the soonest start when the order does not matter. The arm's reach is the real IK of the
strategy's own ``Motion`` (on an in-process sim cell, no bus)."""

from __future__ import annotations

import math
from typing import Iterator

import numpy as np
import pytest

from bridge.sim.physics import SimCell
from services.strategy import predictive
from services.strategy.geometry import TeamGeometry
from services.strategy.turntable import DiskBlock, TurntableModel
from pickbus.testing.sim_motion import SimMotion
from pickbus.world.config import load_world

WORLD = load_world()
TEAM = "blue"
OMEGA = 0.056  # rad/s, the disk's speed in the matches
R = 0.25       # m from the disk centre


@pytest.fixture
def motion() -> Iterator[SimMotion]:
    cell = SimCell(WORLD, seed=0, teams=(TEAM,), camera=False)
    try:
        yield SimMotion(cell, WORLD, TEAM)
    finally:
        cell.close()


def _model(geo: TeamGeometry, omega: float, at_deg: dict[str, float]) -> TurntableModel:
    """Blocks at ``R`` and polar angles (deg from the arc's middle, in insertion order) at t = 0."""
    m = TurntableModel(centre=geo.turntable_xyz.copy(), omega=omega, omega_std=0.0, t_look=0.0)
    z = float(geo.turntable_xyz[2]) + 0.5 * geo.edge
    for name, deg in at_deg.items():
        a = geo.nearest_angle + math.radians(deg) * math.copysign(1.0, omega)
        p = geo.turntable_xyz[:2] + R * np.array([math.cos(a), math.sin(a)])
        m.blocks[name] = DiskBlock(name, np.array([p[0], p[1], z]), 0.0, 0.0)
    return m


def test_the_block_that_leaves_first_goes_first(motion: SimMotion) -> None:
    geo = TeamGeometry.from_world(WORLD, TEAM)
    # "behind" is listed first and can start as soon as "ahead" (both inside the arc now), but
    # "ahead" leaves the reach within ~5 s: soonest-start (ties in listing order) takes "behind"
    # and loses "ahead"; "behind" is still in reach one cycle after "ahead"
    model = _model(geo, OMEGA, {"behind": -20.0, "ahead": 12.0})
    wins = {n: predictive.reach_window(motion, geo, model, n, 0.5, 30.5) for n in model.blocks}
    assert all(w is not None for w in wins.values()), wins
    a, b = wins["ahead"], wins["behind"]
    assert a is not None and b is not None
    # a cycle after which "behind" is still in reach after "ahead", but not the other way round
    cycle = 0.5 * ((a.t_exit - b.t_start) + (b.t_exit - a.t_start))
    assert a.t_start + cycle <= b.t_exit and b.t_start + cycle > a.t_exit and cycle > 1.0, (a, b)
    greedy = predictive.choose_target(motion, geo, model, 0.5)
    assert greedy is not None and greedy.name == "behind"
    ahead = predictive.choose_target(motion, geo, model, 0.5, cycle_s=cycle, t_last=200.0)
    assert ahead is not None and ahead.name == "ahead"
    assert motion.counters.get("choose_lookahead") == 1
    # the second interception must also start before the last allowed start, else order is free
    late = predictive.choose_target(motion, geo, model, 0.5, cycle_s=cycle, t_last=a.t_start + 0.5 * cycle)
    assert late is not None and late.name == "behind"


def test_far_apart_blocks_keep_the_soonest_start(motion: SimMotion) -> None:
    geo = TeamGeometry.from_world(WORLD, TEAM)
    # one block in the arc now, the other a quarter turn away: no order makes a difference
    model = _model(geo, OMEGA, {"later": -80.0, "now": 0.0})
    plan = predictive.choose_target(motion, geo, model, 0.5, cycle_s=12.0, t_last=200.0)
    assert plan is not None and plan.name == "now"
    assert motion.counters.get("choose_lookahead") == 0


@pytest.mark.parametrize("seen, n_frames, in_views, age_s, verdict", [
    (True, 6, True, 1.0, "seen"),          # the hover look refreshed the target: descend on it
    (False, 0, False, 2.0, "blind"),       # no frame at all, a fresh arc sighting: descend on the model
    (False, 0, False, predictive.BLIND_MAX_AGE_S + 1.0, "gone"),   # no frame and an old sighting
    (False, 6, False, 2.0, "gone"),        # frames without the target: it is not where predicted
    (False, 6, True, 2.0, "unconfirmed"),  # detected but not taken into the model: descend on it
])
def test_the_hover_look_descends_blind_only_without_frames(seen: bool, n_frames: int, in_views: bool,
                                                           age_s: float, verdict: str) -> None:
    assert predictive.hover_verdict(seen, n_frames, in_views, age_s) == verdict
