"""The declared wiring of ``pickbus gripper`` (:mod:`.service`), the Franka Hand as blocking operations.

Job: say which key-table rows the gripper service needs and makes, for ``pickbus graph --check`` and
the architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus).
Output: :data:`WIRING`; ``<arm>`` is each arm it serves.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(
    inputs=(K.GRIPPER_STATE, K.COMMAND_RESULT),
    outputs=(K.GRIPPER_COMMAND, K.GRIPPER_EVENTS, K.GRIPPER_ACTION),
)
