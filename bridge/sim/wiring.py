"""The declared wiring of ``pickbus sim`` (:mod:`.node`): the MuJoCo bridge, each simulated arm.

Job: say which key-table rows the sim makes and follows, for ``pickbus graph --check`` and the
architecture graph (:mod:`pickbus.launch.wiring` collects it). Inputs: none (a value, no bus).
Output: :data:`WIRING`; ``<arm>`` is each arm of ``PICKBUS_TEAMS``.
"""

from __future__ import annotations

from pickbus.bus import keys as K
from pickbus.bus.wiring import Wiring

WIRING = Wiring(
    # commands are followed when sent; detections pace the camera (PICKBUS_PACE=perception), the
    # demand renders frames on request, the done markers advance lockstep time
    optional=(K.JOINT_TARGET, K.JOINT_TRAJECTORY, K.JOINT_STREAM, K.STOP, K.GRIPPER_COMMAND, K.RECOVER, K.DETECTIONS,
              K.MATCH_START, K.CAMERA_DEMAND, K.LOCKSTEP_DONE, K.LEASE_HEARTBEAT),
    outputs=(K.CLOCK, K.JOINT_STATE, K.GRIPPER_STATE, K.CAMERA_IMAGE, K.MOTION_STATE, K.COMMAND_RESULT,
             K.ROBOT_STATUS, K.LEASE, K.LEASE_STATE, K.SIM_TRUTH, K.OVERVIEW_IMAGE, K.MID_IMAGE, K.MID_DEPTH,
             K.LOCKSTEP_RELEASE, K.LOCKSTEP_STATE),
)
