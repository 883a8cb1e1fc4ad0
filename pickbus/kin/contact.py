"""Contact readings of the arm, from what a Panda reports: the TCP force estimated from the
external joint torques, and how far a blocked descent holds the TCP above its reference.

Used by a client that watches a guarded move (:mod:`services.strategy.motion`) and by the
bridge's contact guard (:mod:`bridge.guard`), so both read contact the same way. Base frame
(``panda_link0``), SI units.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from pickbus.geometry import FloatArray

from .fk import DEFAULT_MODEL, fk_tcp, jacobian
from .panda import PandaModel

__all__ = ["tcp_force", "tcp_lag_z"]

#: relative singular-value cut-off of ``pinv(J^T)``: near a singularity the force along the lost
#: direction is not observable, so it is left out rather than amplified
RCOND = 1e-3


def tcp_force(q: ArrayLike, tau_ext: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> FloatArray:
    """External force on the TCP, ``F = pinv(J^T) tau_ext`` rows 0-2: (3,) N, base frame.
    ``q`` (7,) rad, ``tau_ext`` (7,) N m."""
    J = jacobian(np.asarray(q, float), model)
    w = np.linalg.lstsq(J.T, np.asarray(tau_ext, float), rcond=RCOND)[0]
    return np.asarray(w[:3], float)


def tcp_lag_z(q: ArrayLike, q_ref: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> float:
    """How far (m, base z) the measured TCP (at ``q``) is above the TCP of the reference the
    controller tracks (``q_ref``); grows when a descent is blocked. 0 if not finite."""
    T = fk_tcp(np.array([q, q_ref], float), model)   # (2, 4, 4): measured, reference
    lag = float(T[0, 2, 3] - T[1, 2, 3])
    return lag if math.isfinite(lag) else 0.0
