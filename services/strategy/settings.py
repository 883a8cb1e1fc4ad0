"""The strategy's settings (``pickbus strategy --help``; ``pickbus config strategy`` shows the effective ones)."""

from __future__ import annotations

import dataclasses

from pickbus.settings import ServiceSettings, arm_setting, setting, world_setting

from .policies import POLICIES

__all__ = ["StrategySettings"]


@dataclasses.dataclass(frozen=True)
class StrategySettings(ServiceSettings):
    """team: the arm it plays. policy: the turntable policy after the static blocks. duration: the
    match length, sim s (the referee's latched MatchStart wins). start_timeout: wall s to wait for the
    sim clock. The instance name defaults to ``strategy-<team>``."""

    team: str = arm_setting("which robot to play", env="PICKBUS_TEAM")
    policy: str = setting("predictive", "turntable policy after the static blocks", env="PICKBUS_POLICY",
                          choices=list(POLICIES))
    duration: float = setting(240.0, "match length, sim seconds from sim time 0", env="PICKBUS_DURATION", low=0.0)
    world: str | None = world_setting()
    start_timeout: float = setting(300.0, "wall seconds to wait for the sim clock before giving up", low=0.0)
