"""The declared wiring of ``pickbus perception`` (:mod:`.service`), one arm's blocks and turntable.

Job: say which key-table rows perception needs and makes, for ``pickbus graph --check`` and the
architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus).
Output: :data:`WIRING`; ``<arm>`` is the instance's arm.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(
    inputs=(K.CAMERA_IMAGE, K.JOINT_STATE),
    optional=(K.MATCH_START, K.DETECTION_DEMAND),   # a client's looks (lockstep camera demand)
    outputs=(K.DETECTIONS, K.TURNTABLE, K.PREDICT, K.DEBUG_IMAGE, K.CAMERA_DEMAND),
)
