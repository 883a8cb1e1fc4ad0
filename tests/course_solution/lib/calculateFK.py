"""Forward kinematics of the Panda (modified DH, as the course's lab 1 computes it)."""

import numpy as np
from math import pi

# alpha_{i-1}, a_{i-1}, d_i per joint, then the flange
DH = [
    (0.0, 0.0, 0.333),
    (-pi / 2, 0.0, 0.0),
    (pi / 2, 0.0, 0.316),
    (pi / 2, 0.0825, 0.0),
    (-pi / 2, -0.0825, 0.384),
    (pi / 2, 0.0, 0.0),
    (pi / 2, 0.088, 0.0),
]
FLANGE_D = 0.107
HAND_D = 0.1034        # end effector (between the fingertips) past the flange
HAND_YAW = -pi / 4     # the hand is turned -45 deg about the flange z


def link(alpha, a, theta, d):
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([[ct, -st, 0, a],
                     [st * ca, ct * ca, -sa, -sa * d],
                     [st * sa, ct * sa, ca, ca * d],
                     [0, 0, 0, 1]])


class FK():

    def forward(self, q):
        """jointPositions (8 x 3): joints 1-7 and the end effector; T0e (4 x 4): the end effector."""
        frames = self.frames(q)
        jointPositions = np.array([T[:3, 3] for T in frames[:7]] + [frames[-1][:3, 3]])
        return jointPositions, frames[-1]

    def frames(self, q):
        """T0i for joints 1..7, then the end effector."""
        T = np.eye(4)
        out = []
        for (alpha, a, d), qi in zip(DH, q):
            T = T @ link(alpha, a, qi, d)
            out.append(T)
        Te = T @ link(0.0, 0.0, HAND_YAW, FLANGE_D + HAND_D)
        out.append(Te)
        return out
