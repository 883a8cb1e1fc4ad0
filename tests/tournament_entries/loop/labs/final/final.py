"""A course entry that loops forever before its ENTER (tests/system/test_tournament.py): a busy loop the
tournament's CPU limit (or the start timeout) must end."""
import rospy

rospy.init_node("team_script")
while True:
    pass
