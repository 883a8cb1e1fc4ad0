"""Gripper service (package ``services.gripper``): the Franka Hand as blocking operations.

Inputs: ``pickbus/<cell>/robot/<arm>/gripper_state`` and ``command_result`` (from the bridge).
Outputs: queryable ``pickbus/<cell>/gripper/<arm>/command`` (GripperCommand -> GripperResult,
answered when the fingers stop, timed in bus/sim seconds); events on
``pickbus/<cell>/gripper/<arm>/events`` (GRASPED, RELEASED, OBJECT_LOST when a held object's width
collapses during transport); commands go to ``pickbus/<cell>/robot/<arm>/gripper_command``.
"""

from services.gripper.hand import GripperService

__all__ = ["GripperService"]
