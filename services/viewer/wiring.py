"""The declared wiring of ``pickbus view`` (:mod:`.service`): the live bus for the Foxglove app.

Job: say what the viewer reads (each input optional: it shows what there is), for ``pickbus graph
--check`` and the architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a
value, no bus). Output: :data:`WIRING` (the viewer's outputs are WebSocket channels, not keys).
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(optional=(K.CLOCK, K.JOINT_STATE, K.CAMERA_IMAGE, K.COMMAND_RESULT, K.ROBOT_STATUS, K.DETECTIONS,
                          K.DEBUG_IMAGE, K.STRATEGY_TF, K.SCORE, K.MATCH_EVENTS, K.SERVICE_STATUS))
