"""The client API: what strategies and users call to drive an arm over the bus.

>>> from pickbus.bus import Node
>>> from pickbus.client import Arm, Gripper
>>> with Node("my-script") as node:                                # doctest: +SKIP
...     arm, hand = Arm(node, "blue"), Gripper(node, "blue")
...     T = arm.fk()                        # T_base_tcp (4, 4) of the current state
...     T[2, 3] -= 0.05
...     arm.move_to_pose(T)                 # IK on the kinematics service, then move and wait
...     held = hand.grasp(0.0508, force=40) # True if the width stays inside the band
...     seen = Detections(node, "blue").latest(max_age_s=1.0)   # {name: Block(T_base_block, ...)}

Every call blocks with a timeout in bus-clock seconds (sim time when the sim runs) and raises a
:class:`~pickbus.errors.PickbusError` subclass with the reason: :class:`MotionError` (refused or
not arrived), :class:`KinematicsError` (with the service's KinCode), BusTimeout.
"""

from pickbus.client.arm import Arm, ArmState, KinematicsError, MotionError
from pickbus.client.detections import Block, Detections, PerceptionError
from pickbus.client.gripper import Gripper, GripperError
from pickbus.client.lease import Lease, LeaseError, lease_for

__all__ = ["Arm", "ArmState", "Block", "Detections", "Gripper", "GripperError", "KinematicsError", "Lease",
           "LeaseError", "MotionError", "PerceptionError", "lease_for"]
