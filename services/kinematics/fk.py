"""Forward kinematics and the geometric Jacobian of the Panda (vectorised numpy).

All functions accept one configuration ``q`` of shape (7,) or a batch of shape (N, 7) (rad) and
return base-frame (``panda_link0``) quantities with the same leading shape.

Frame stack returned by :func:`fk_frames`, index -> frame:
``0..6`` = ``T_base_link1 .. T_base_link7``, ``7`` = ``T_base_flange``, ``8`` = ``T_base_tcp``.
"""

from __future__ import annotations

import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .panda import DOF, PandaModel

__all__ = [
    "FRAME_NAMES",
    "FLANGE",
    "TCP",
    "fk_frames",
    "fk_tcp",
    "fk_flange",
    "jacobian",
    "fk_and_jacobian",
    "DEFAULT_MODEL",
]

#: Names of the frames returned by :func:`fk_frames`, in order.
FRAME_NAMES: tuple[str, ...] = tuple(f"link{i}" for i in range(1, 8)) + ("flange", "tcp")
FLANGE = 7
TCP = 8
DEFAULT_MODEL = PandaModel()

F64 = NDArray[np.float64]


class _Consts(NamedTuple):
    C: F64  # (7, 4, 4): RotX(alpha_{i-1}) TransX(a_{i-1}) per joint
    d: F64  # (7,)
    T_7_tcp: F64  # (4, 4): link7 -> tcp
    T_7_flange: F64  # (4, 4)


@lru_cache(maxsize=16)
def _consts(model: PandaModel) -> _Consts:
    C = np.zeros((DOF, 4, 4))
    for i, (alpha, a) in enumerate(zip(model.dh_alpha, model.dh_a)):
        ca, sa = math.cos(alpha), math.sin(alpha)
        C[i] = [[1, 0, 0, a], [0, ca, -sa, 0], [0, sa, ca, 0], [0, 0, 0, 1]]
    T_7_f = np.eye(4)
    T_7_f[2, 3] = model.flange_d_m
    return _Consts(C, np.array(model.dh_d), T_7_f @ model.T_flange_tcp, T_7_f)


def _as_q(q: ArrayLike) -> F64:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape[-1:] != (DOF,):
        raise ValueError(f"q must have shape (7,) or (N, 7), got {arr.shape}")
    return arr


def fk_frames(q: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> F64:
    """All frames ``T_base_<frame>`` for :data:`FRAME_NAMES`.

    q: (7,) or (N, 7) rad. Returns (9, 4, 4) or (N, 9, 4, 4); translations in m.
    Raises ValueError on a wrong shape (this is a library function; callers validate input).
    """
    qa = _as_q(q)
    single = qa.ndim == 1
    qb = qa.reshape(-1, DOF)
    k = _consts(model)
    n = qb.shape[0]
    c, s = np.cos(qb), np.sin(qb)
    Z = np.zeros((n, DOF, 4, 4))
    Z[..., 0, 0] = c
    Z[..., 0, 1] = -s
    Z[..., 1, 0] = s
    Z[..., 1, 1] = c
    Z[..., 2, 2] = 1.0
    Z[..., 2, 3] = k.d
    Z[..., 3, 3] = 1.0
    local = k.C @ Z  # (n, 7, 4, 4): T_{i-1,i}
    out = np.empty((n, 9, 4, 4))
    out[:, 0] = local[:, 0]
    for i in range(1, DOF):
        out[:, i] = out[:, i - 1] @ local[:, i]
    out[:, FLANGE] = out[:, 6] @ k.T_7_flange
    out[:, TCP] = out[:, 6] @ k.T_7_tcp
    return out[0] if single else out


def fk_tcp(q: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> F64:
    """``T_base_tcp``: (4, 4) for q (7,), (N, 4, 4) for q (N, 7)."""
    return fk_frames(q, model)[..., TCP, :, :]


def fk_flange(q: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> F64:
    """``T_base_flange``: (4, 4) for q (7,), (N, 4, 4) for q (N, 7)."""
    return fk_frames(q, model)[..., FLANGE, :, :]


def _jac_from_frames(frames: F64) -> F64:
    z = frames[..., :DOF, :3, 2]  # (..., 7, 3) joint axes
    o = frames[..., :DOF, :3, 3]  # (..., 7, 3) joint origins
    p = frames[..., TCP, :3, 3]  # (..., 3)
    r = p[..., None, :] - o
    J = np.empty(frames.shape[:-3] + (6, DOF))
    zx, zy, zz = z[..., 0], z[..., 1], z[..., 2]
    rx, ry, rz = r[..., 0], r[..., 1], r[..., 2]
    J[..., 0, :] = zy * rz - zz * ry  # z x r (np.cross is slow on small arrays)
    J[..., 1, :] = zz * rx - zx * rz
    J[..., 2, :] = zx * ry - zy * rx
    J[..., 3:, :] = np.swapaxes(z, -1, -2)
    return J


def jacobian(q: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> F64:
    """Geometric Jacobian at the TCP in the base frame: (6, 7) or (N, 6, 7).

    Rows 0-2: linear velocity of the TCP origin (m/s per rad/s); rows 3-5: angular velocity
    (rad/s per rad/s). ``[v; w] = J @ dq``.
    """
    return _jac_from_frames(fk_frames(q, model))


def fk_and_jacobian(q: ArrayLike, model: PandaModel = DEFAULT_MODEL) -> tuple[F64, F64]:
    """``(T_base_tcp, J)`` from one FK pass: (4, 4) and (6, 7), or batched."""
    frames = fk_frames(q, model)
    return frames[..., TCP, :, :], _jac_from_frames(frames)
