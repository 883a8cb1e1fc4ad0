"""A course entry that enters the match and then only waits (tests/system/test_tournament.py): its arm gets no
command from it, so any command the sim takes for that arm came from somebody else."""
import time

import rospy
from core.interfaces import ArmController

rospy.init_node("team_script")
arm = ArmController()
input("\nWaiting for start... Press ENTER to begin!\n")
print("IDLE: entered", flush=True)
while True:
    time.sleep(1.0)   # the bus clock under pickbus course run
