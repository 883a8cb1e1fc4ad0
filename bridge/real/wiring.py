"""The declared wiring of ``pickbus gateway`` (:mod:`.node`): a real Panda/FR3 through libfranka.

Job: say which key-table rows the gateway makes and follows, for ``pickbus graph --check`` and the
architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus).
Output: :data:`WIRING`; ``<arm>`` is the gateway's arm. The eye-in-hand images of a real cell come
from ``pickbus camera``, not from the gateway.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(
    optional=(K.JOINT_TARGET, K.JOINT_TRAJECTORY, K.JOINT_STREAM, K.STOP, K.GRIPPER_COMMAND, K.RECOVER,
              K.MATCH_START, K.LEASE_HEARTBEAT),
    outputs=(K.JOINT_STATE, K.GRIPPER_STATE, K.MOTION_STATE, K.COMMAND_RESULT, K.ROBOT_STATUS, K.LEASE,
             K.LEASE_STATE),
)
