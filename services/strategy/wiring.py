"""The declared wiring of ``pickbus strategy`` (:mod:`.service`), one team's match.

Job: say which key-table rows the strategy needs and makes, for ``pickbus graph --check`` and the
architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus).
Output: :data:`WIRING`; ``<arm>`` is the team.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(
    # the match clock, the arm (pickbus.client.Arm: motions, its lease), the gripper service, perception
    inputs=(K.CLOCK, K.JOINT_STATE, K.MOTION_STATE, K.COMMAND_RESULT, K.LEASE, K.GRIPPER_STATE, K.GRIPPER_EVENTS,
            K.GRIPPER_ACTION, K.DETECTIONS, K.TURNTABLE, K.PREDICT, K.PLAN),
    # a successor resumes from the latched state; the match start, when one was published
    optional=(K.MATCH_START, K.STRATEGY_STATE, K.LEASE_STATE, K.JACOBIAN, K.IK, K.FK),
    outputs=(K.JOINT_TARGET, K.JOINT_TRAJECTORY, K.STOP, K.RECOVER, K.STRATEGY_STATE, K.DETECTION_DEMAND,
             K.LEASE_HEARTBEAT),
)
