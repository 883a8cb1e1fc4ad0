"""Kinematics library of the Panda (installed as ``pickbus.services.kinematics``): pure functions,
no bus code. FK and Jacobian (:mod:`.fk`), IK solvers (:mod:`.ik`), trajectory planning and safety
checks (:mod:`.plan`), pose helpers (:mod:`.poses`), robot constants (:mod:`.panda`)."""

from .fk import FRAME_NAMES, fk_and_jacobian, fk_flange, fk_frames, fk_tcp, jacobian
from .panda import NEUTRAL_Q, PandaModel

__all__ = [
    "FRAME_NAMES",
    "NEUTRAL_Q",
    "PandaModel",
    "fk_and_jacobian",
    "fk_flange",
    "fk_frames",
    "fk_tcp",
    "jacobian",
]
