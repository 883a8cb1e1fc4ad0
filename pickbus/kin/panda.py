"""Franka Emika Panda constants: modified (Craig) DH, joint limits, tool offset.

Every kinematics function takes a :class:`PandaModel` (default: the published values gathered in
``challenge.md``), so that a world configuration can override any number without touching code.

Frames: ``base`` is ``panda_link0``; ``link_i`` is the modified-DH frame of joint ``i`` (joint ``i``
rotates about its z axis; these are the MuJoCo Menagerie ``link1..link7`` bodies); ``flange`` is
0.107 m along z of ``link7``; ``tcp`` is ``tcp_offset_m`` past the flange along its z, rotated by
``tcp_yaw_rad`` about z (the Menagerie ``hand`` body is the flange rotated by ``tcp_yaw_rad``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np

from pickbus.geometry import FloatArray, invert_pose, make_pose, rot_z

if TYPE_CHECKING:
    from pickbus.world.config import WorldConfig
    from pickbus.world.sections import PandaConfig

__all__ = ["PandaModel", "NEUTRAL_Q", "DOF"]

DOF = 7

#: Neutral ("ready") joint configuration, rad.
NEUTRAL_Q: tuple[float, ...] = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)

_F = tuple[float, ...]


def _vector(field: str, doc: str) -> "cached_property[FloatArray]":
    """A cached (7,) float64 array view of the tuple field ``field`` of a :class:`PandaModel`."""

    def get(self: "PandaModel") -> FloatArray:
        return np.array(getattr(self, field), dtype=np.float64)

    get.__doc__ = doc
    return cached_property(get)


@dataclass(frozen=True)
class PandaModel:
    """Kinematic and limit parameters of one Panda arm (SI units: m, rad, s).

    ``dh_alpha[i]``, ``dh_a[i]``, ``dh_d[i]`` are alpha_{i-1}, a_{i-1}, d_i of joint ``i+1``
    (modified DH, Craig): ``T_{i-1,i} = RotX(alpha) TransX(a) RotZ(q_i) TransZ(d)``.
    """

    dh_alpha: _F = (0.0, -math.pi / 2, math.pi / 2, math.pi / 2, -math.pi / 2, math.pi / 2, math.pi / 2)
    dh_a: _F = (0.0, 0.0, 0.0, 0.0825, -0.0825, 0.0, 0.088)
    dh_d: _F = (0.333, 0.0, 0.316, 0.0, 0.384, 0.0, 0.0)
    flange_d_m: float = 0.107
    tcp_offset_m: float = 0.1034
    tcp_yaw_rad: float = -math.pi / 4
    q_lower: _F = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
    q_upper: _F = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
    v_max: _F = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)
    a_max: _F = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
    j_max: _F = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)
    tau_max: _F = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
    q_neutral: _F = NEUTRAL_Q

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                if len(v) != DOF:
                    raise ValueError(f"PandaModel.{f.name}: expected {DOF} values, got {len(v)}")
                object.__setattr__(self, f.name, tuple(float(x) for x in v))
            elif not math.isfinite(float(v)):
                raise ValueError(f"PandaModel.{f.name} must be finite, got {v!r}")
        if any(lo >= hi for lo, hi in zip(self.q_lower, self.q_upper)):
            raise ValueError("PandaModel: every q_lower must be < q_upper")

    @cached_property
    def derived(self) -> dict[str, Any]:
        """Per-model cache for derived constants of other modules (the model is frozen, so they
        never go stale; an attribute lookup is much cheaper than hashing the dataclass)."""
        return {}

    # numpy views (cached; the dataclass is frozen so they never go stale)
    lower = _vector("q_lower", "Joint lower limits, rad, (7,).")
    upper = _vector("q_upper", "Joint upper limits, rad, (7,).")
    vmax = _vector("v_max", "Velocity limits, rad/s, (7,).")
    amax = _vector("a_max", "Acceleration limits, rad/s^2, (7,).")
    jmax = _vector("j_max", "Jerk limits, rad/s^3, (7,).")
    neutral = _vector("q_neutral", "Neutral configuration, rad, (7,).")

    @cached_property
    def center(self) -> FloatArray:
        """Middle of each joint range, rad, (7,)."""
        return (self.lower + self.upper) / 2

    @cached_property
    def T_flange_tcp(self) -> FloatArray:
        """Tool transform ``T_flange_tcp`` (4, 4): ``tcp_offset_m`` along z, turned by ``tcp_yaw_rad``."""
        return make_pose(rot_z(self.tcp_yaw_rad), (0.0, 0.0, self.tcp_offset_m))

    @cached_property
    def T_tcp_flange(self) -> FloatArray:
        """Inverse of :attr:`T_flange_tcp`, (4, 4)."""
        return invert_pose(self.T_flange_tcp)

    def within_limits(self, q: FloatArray, tol: float = 0.0) -> bool:
        """True if every joint of ``q`` (7,) is inside ``[lower - tol, upper + tol]``."""
        return bool(np.all(q >= self.lower - tol) and np.all(q <= self.upper + tol))

    def with_overrides(self, **kwargs: Any) -> "PandaModel":
        """A copy with some fields replaced (validated)."""
        return replace(self, **kwargs)

    @classmethod
    def from_world(cls, world: "WorldConfig | PandaConfig | None") -> "PandaModel":
        """Build from the world configuration (:class:`pickbus.world.config.WorldConfig`, or its
        ``panda`` section); ``None`` gives the ``challenge.md`` defaults. Raises ValueError if the
        values are inconsistent (e.g. not 7 joints, or a DH table without the flange row)."""
        if world is None:
            return cls()
        p: Any = getattr(world, "panda", world)
        dh = tuple(tuple(float(x) for x in row) for row in p.dh_modified)
        if len(dh) != DOF + 1 or any(len(row) != 3 for row in dh):
            raise ValueError(f"panda.dh_modified must have {DOF + 1} rows of [alpha, a, d]")
        if dh[DOF][0] != 0.0 or dh[DOF][1] != 0.0:
            raise ValueError("panda.dh_modified flange row must be [0, 0, d]")
        return cls(
            dh_alpha=tuple(r[0] for r in dh[:DOF]),
            dh_a=tuple(r[1] for r in dh[:DOF]),
            dh_d=tuple(r[2] for r in dh[:DOF]),
            flange_d_m=dh[DOF][2],
            tcp_offset_m=float(p.tcp_offset),
            tcp_yaw_rad=float(p.tcp_yaw),
            q_lower=tuple(p.joint_lower),
            q_upper=tuple(p.joint_upper),
            v_max=tuple(p.velocity_limit),
            a_max=tuple(p.acceleration_limit),
            j_max=tuple(p.jerk_limit),
            tau_max=tuple(p.torque_limit),
            q_neutral=tuple(p.neutral),
        )
