"""
Final project: pick the static blocks from our platform and stack them on the goal platform.

Written against the course framework (core.interfaces, core.utils, rospy) with our own
kinematics in lib/. Run with final.launch team:=red|blue (or `pickbus course run`).
"""

import sys
import numpy as np
from math import pi, atan2

import rospy
# Common interfaces for interacting with both the simulation and real environments!
from core.interfaces import ArmController
from core.interfaces import ObjectDetector

# for timing that is consistent with simulation or real time as appropriate
from core.utils import time_in_seconds

from lib.calculateFK import FK
from lib.IK_position_null import IK

BLOCK = 0.0508          # block edge (m)
PLATFORM_Z = 0.200      # platform top in the base frame (m)
LOOK_HEIGHT = 0.50      # end effector height when looking at the static platform
ABOVE = 0.12            # approach height above a grasp or a placement
GRASP_ABOVE_CENTRE = 0.004
RELEASE_GAP = 0.008


def top_down(x, y, z, yaw=0.0):
    """End-effector pose pointing straight down at (x, y, z), turned by yaw about the vertical."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, s, 0, x],
                     [s, -c, 0, y],
                     [0, 0, -1, z],
                     [0, 0, 0, 1]])


def grasp_yaw(H_base_block):
    """Yaw of a block face normal that is horizontal, folded into [-pi/4, pi/4]."""
    R = H_base_block[:3, :3]
    up = int(np.argmax(np.abs(R[2, :])))
    side = R[:, (up + 1) % 3]
    yaw = atan2(side[1], side[0])
    return (yaw + pi / 4) % (pi / 2) - pi / 4


def solve(ik, T, seed):
    q, ok, _ = ik.inverse(T, seed)
    if not ok:
        print("IK failed for\n", np.round(T, 3))
        return None
    return q


def block_in_base(fk, arm, detector, H_camera_block):
    _, T0e = fk.forward(arm.get_positions())
    return T0e @ detector.get_H_ee_camera() @ H_camera_block


def static_blocks(fk, arm, detector, tries=10):
    """Our static blocks seen from where the arm is: [(name, H_base_block)]."""
    for _ in range(tries):
        rospy.sleep(0.3)   # a fresh image from where we stopped
        seen = [(name, block_in_base(fk, arm, detector, H)) for (name, H) in detector.get_detections()
                if 'static' in name]
        if seen:
            return seen
    return []


if __name__ == "__main__":
    try:
        team = rospy.get_param("team") # 'red' or 'blue'
    except KeyError:
        print('Team must be red or blue - make sure you are running final.launch!')
        exit()

    rospy.init_node("team_script")
    arm = ArmController()
    detector = ObjectDetector()

    start_position = np.array([-0.01779206, -0.76012354,  0.01978261, -2.34205014, 0.02984053, 1.54119353+pi/2, 0.75344866])
    arm.safe_move_to_position(start_position) # on your mark!

    print("\n****************")
    if team == 'blue':
        print("** BLUE TEAM  **")
    else:
        print("**  RED TEAM  **")
    print("****************")
    input("\nWaiting for start... Press ENTER to begin!\n") # get set!
    print("Go!\n") # go!

    # STUDENT CODE HERE
    t_start = time_in_seconds()
    fk = FK()
    ik = IK()
    arm.set_arm_speed(0.4)

    side = 1 if team == 'blue' else -1
    static_xy = (0.562, 0.169 * side)
    goal_xy = (0.562, -0.169 * side)
    H_ee_camera = detector.get_H_ee_camera()
    # look at the platform with the camera (it sits H_ee_camera[0, 3] ahead of the hand) above it
    q_look = solve(ik, top_down(static_xy[0] - H_ee_camera[0, 3], static_xy[1], LOOK_HEIGHT), start_position)
    if q_look is None:
        sys.exit(1)

    level = 0
    misses = 0
    while level < 4 and misses < 3 and not rospy.is_shutdown():
        arm.safe_move_to_position(q_look)
        seen = static_blocks(fk, arm, detector)
        print("I see", [name for name, _ in seen])
        if not seen:
            break
        # the block nearest the platform centre first
        name, H = min(seen, key=lambda b: np.hypot(b[1][0, 3] - static_xy[0], b[1][1, 3] - static_xy[1]))
        x, y, z = H[:3, 3]
        yaw = grasp_yaw(H)
        q_above = solve(ik, top_down(x, y, z + ABOVE, yaw), q_look)
        q_grasp = solve(ik, top_down(x, y, z + GRASP_ABOVE_CENTRE, yaw), q_above if q_above is not None else q_look)
        if q_above is None or q_grasp is None:
            misses += 1
            continue

        arm.exec_gripper_cmd(0.08)
        arm.safe_move_to_position(q_above)
        arm.safe_move_to_position(q_grasp)
        arm.exec_gripper_cmd(0.045, 50)
        width = sum(arm.get_gripper_state()['position'])
        arm.safe_move_to_position(q_above)
        if not 0.035 < width < 0.065:
            print("missed", name, "(gripper width %.4f)" % width)
            misses += 1
            continue

        z_place = PLATFORM_Z + level * BLOCK + BLOCK / 2 + RELEASE_GAP
        q_goal_above = solve(ik, top_down(goal_xy[0], goal_xy[1], z_place + ABOVE), q_above)
        q_place = solve(ik, top_down(goal_xy[0], goal_xy[1], z_place), q_goal_above if q_goal_above is not None else q_above)
        if q_goal_above is None or q_place is None:
            break
        arm.safe_move_to_position(q_goal_above)
        arm.safe_move_to_position(q_place)
        arm.exec_gripper_cmd(0.08)
        arm.safe_move_to_position(q_goal_above)
        level += 1
        print("stacked", name, "at level", level, "t = %.1f s" % (time_in_seconds() - t_start))

    print("done: %d blocks stacked in %.1f s" % (level, time_in_seconds() - t_start))
    # END STUDENT CODE
