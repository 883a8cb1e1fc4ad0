"""The match model: what one team's strategy believes about its match, in one dataclass.

:class:`MatchModel` is shared by everything that decides or reports: the state machine's handlers
(:mod:`.match_fsm`), the RESUME state (:mod:`.resume`), the placement escalation (:mod:`.escalate`)
and the published :class:`StrategyState` (:mod:`.state_msg`). Each reads and writes the model's
public fields; none reaches into another's object. :class:`MatchPorts` are the handles they act
through (the node, the motion layer, the detections client).

Units: m, rad, bus s (``t_*`` fields and the times in ``recover_times``). Frames: the world frame
(``geo``'s poses, the stack's, the turntable model's).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

from pickbus.bus.node import Node
from pickbus.client import Detections
from pickbus.world.config import WorldConfig

from .calibration import CameraCorrection
from .failures import FailureMemory
from .geometry import TeamGeometry
from .motion import Motion
from .policies import Policy, make_policy
from .predictive import Intercept
from .stacking import HeldBlock, StackModel
from .states import State
from .static import StaticTarget
from .turntable import TurntableModel

__all__ = ["MatchStats", "MatchModel", "MatchPorts", "STATIC_BLOCKS"]

#: static blocks per team (``static_<team>_0`` .. ``_3``)
STATIC_BLOCKS = 4


@dataclass
class MatchStats:
    """Outcome figures kept by the state machine (also logged in the final summary)."""

    static_placed: int = 0
    dynamic_placed: int = 0
    grasp_failures: int = 0
    grasp_retries: int = 0
    t_fourth_static_s: float | None = None
    transitions: int = 0
    place_failures: int = 0
    recoveries: int = 0
    by_state_s: dict[str, float] = field(default_factory=dict)


class MatchPorts(NamedTuple):
    """What the match logic acts through: the bus node, the arm and hand, the camera's detections."""

    node: Node
    motion: Motion
    perceiver: Detections


@dataclass
class MatchModel:
    """One team's beliefs about its match (see the module doc)."""

    team: str
    policy: Policy
    geo: TeamGeometry
    stack: StackModel
    turntable: TurntableModel
    #: grasp attempts of one static block before it is given up
    max_attempts: int = 3
    corr: CameraCorrection = field(default_factory=CameraCorrection)
    stats: MatchStats = field(default_factory=MatchStats)
    state: State = State.INIT
    #: the block in the hand (None: the hand is believed free)
    held: HeldBlock | None = None
    #: the static blocks of the last look, the one to pick first
    targets: list[StaticTarget] = field(default_factory=list)
    #: static blocks of this team on the stack or known gone from the platform
    static_done: set[str] = field(default_factory=set)
    #: failed grasps per block name (``_spot``: looks that saw no static block)
    attempts: dict[str, int] = field(default_factory=dict)
    #: every block placed on the stack so far (a fallen one put back is not counted twice)
    placed_names: set[str] = field(default_factory=set)
    #: blocks seen lying off the stack after a topple, nearest first
    fallen: list[StaticTarget] = field(default_factory=list)
    fallen_tried: set[str] = field(default_factory=set)
    #: stack level -> blocks set aside there (placement failed)
    aside: dict[int, set[str]] = field(default_factory=dict)
    #: failures per (step, plan): what RECOVER must not repeat
    failures: FailureMemory = field(default_factory=FailureMemory)
    #: the interception chosen by CHOOSE_TARGET for INTERCEPT
    plan: Intercept | None = None
    #: s from an interception's descent to the next possible one (a running estimate)
    cycle_s: float = 16.0
    #: bus s of the last interception's descent (None: not measured since)
    last_descend: float | None = None
    periodic_descents: int = 0
    #: bus s of the recent recoveries (a burst of them backs off)
    recover_times: list[float] = field(default_factory=list)
    #: recoveries with the block in hand since the last placement
    place_retries: int = 0

    @classmethod
    def for_team(cls, world: WorldConfig, team: str, policy: str, max_attempts: int = 3) -> "MatchModel":
        """An empty model of ``team``'s match under ``policy`` (ConfigError naming the valid ones)."""
        geo = TeamGeometry.from_world(world, team)
        return cls(team=team, policy=make_policy(policy), geo=geo, max_attempts=max_attempts,
                   stack=StackModel(site=geo.stack_site(), goal_top_z=float(geo.goal_xyz[2])),
                   turntable=TurntableModel(centre=geo.turntable_xyz.copy()))

    def static_names(self) -> set[str]:
        """Every static block of this team."""
        return {f"static_{self.team}_{i}" for i in range(STATIC_BLOCKS)}

    def given_up(self) -> set[str]:
        """Blocks whose grasp failed ``max_attempts`` times."""
        return {n for n, k in self.attempts.items() if k >= self.max_attempts}

    def static_possible(self) -> bool:
        """Whether a static block is left to try."""
        return len(self.static_done | self.given_up()) < STATIC_BLOCKS
