"""The declared wiring of ``pickbus referee`` (:mod:`.service`): the score from ground truth.

Job: say which key-table rows the referee needs and makes, for ``pickbus graph --check`` and the
architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus).
Output: :data:`WIRING`.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(
    inputs=(K.CLOCK, K.SIM_TRUTH),
    optional=(K.MATCH_START,),   # an operator's start of a wall-clock cell
    outputs=(K.SCORE, K.MATCH_EVENTS, K.MATCH_START),
)
