"""The referee's settings (``pickbus referee --help``; ``pickbus config referee`` shows the effective ones)."""

from __future__ import annotations

import dataclasses

from pickbus.settings import ServiceSettings, arms_setting, setting, world_setting

__all__ = ["RefereeSettings"]


@dataclasses.dataclass(frozen=True)
class RefereeSettings(ServiceSettings):
    """duration: the match length, sim s from sim time 0. teams: the teams scored. world: the world
    config (None: the packaged one). exit_on_final: exit 0 a few wall s after the final score."""

    duration: float = setting(240.0, "match length, sim seconds from sim time 0", env="PICKBUS_DURATION", low=0.0)
    teams: tuple[str, ...] = arms_setting("teams to score, comma-separated")
    world: str | None = world_setting()
    exit_on_final: bool = setting(False, "exit 0 a few wall s after the final score (compose's match: `up "
                                  "--exit-code-from referee` ends with it)", env="PICKBUS_EXIT_ON_FINAL")
