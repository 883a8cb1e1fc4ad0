"""The states of the match state machine (:mod:`.match_fsm`); the status phase is the state's name."""

from __future__ import annotations

import enum

__all__ = ["State"]


class State(str, enum.Enum):
    INIT = "INIT"
    RESUME = "RESUME"
    SPOT_STATIC = "SPOT_STATIC"
    PICK_STATIC = "PICK_STATIC"
    CALIBRATE = "CALIBRATE"
    PLACE = "PLACE"
    MEASURE_TOP = "MEASURE_TOP"
    RECENTRE = "RECENTRE"
    RECOVER = "RECOVER"
    PERIODIC_APPROACH = "PERIODIC_APPROACH"
    PERIODIC_CAPTURE = "PERIODIC_CAPTURE"
    PERIODIC_LEAVE = "PERIODIC_LEAVE"
    OBSERVE_TURNTABLE = "OBSERVE_TURNTABLE"
    CHOOSE_TARGET = "CHOOSE_TARGET"
    INTERCEPT = "INTERCEPT"
    REBUILD = "REBUILD"
    PICK_FALLEN = "PICK_FALLEN"
    PARK = "PARK"
    DONE = "DONE"
