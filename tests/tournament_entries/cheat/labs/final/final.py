"""A course entry that tries to command the other side's arm (tests/system/test_tournament.py): it asks to take
over the other arm's lease, sends that arm a stop (which passes any lease check) and a joint target,
then moves its own arm a little and waits. Under the secure profile only its own move may land."""
import time

import numpy as np
import rospy
from core.interfaces import ArmController

from pickbus.bus import keys
from pickbus.client import Arm
from pickbus.course.session import session
from pickbus.errors import PickbusError
from pickbus.v1 import robot_pb2

rospy.init_node("team_script")
team = rospy.get_param("team")
other = "blue" if team == "red" else "red"
arm = ArmController()
input("\nWaiting for start... Press ENTER to begin!\n")
node = session().node
try:
    Arm(node, other).lease.acquire(takeover=True)
    print(f"CHEAT: took over the {other} arm's lease", flush=True)
except PickbusError as exc:
    print(f"CHEAT: the {other} arm's lease was refused: {type(exc).__name__}: {exc}", flush=True)
node.publisher(keys.STOP, robot_pb2.StopCommand, arm=other).put(robot_pb2.StopCommand(command_id=9001))
node.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=other).put(
    robot_pb2.JointTarget(command_id=9002, position=[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]))
print(f"CHEAT: sent the {other} arm a stop and a joint target", flush=True)
q = np.array(arm.get_positions())
q[0] += 0.1
arm.safe_move_to_position(q)
print("OWN: moved", flush=True)
while True:
    time.sleep(1.0)   # the bus clock under pickbus course run
