"""The IK interface of the Panda TCP: result type, codes, the never-raise wrapper, the registry.

Every solver subclasses :class:`IKSolver` and registers itself by name with :func:`register`;
:func:`make_solver` builds one by name (the solvers of :mod:`pickbus.kin.ik` are registered when
the package is imported). ``solve`` takes ``T_base_tcp`` (4, 4, base frame ``panda_link0``, m)
and a seed (7,) rad and returns an :class:`IKResult`; bad input gives an error code, never an
exception.
"""

from __future__ import annotations

import math
import os
import time
from abc import ABC, abstractmethod
from enum import IntEnum
from typing import Callable, ClassVar, NamedTuple, TypeVar

import numpy as np
from numpy.typing import ArrayLike

from pickbus.errors import ConfigError
from pickbus.geometry import FloatArray

from ..fk import DEFAULT_MODEL, fk_tcp
from ..panda import DOF, PandaModel
from ..poses import ORTHO_TOL, check_pose, pose_error

__all__ = [
    "IKCode",
    "IKResult",
    "Attempt",
    "IKSolver",
    "SOLVERS",
    "register",
    "make_solver",
    "nan_q",
    "twist_error",
]



def deterministic() -> bool:
    """True under ``PICKBUS_CLOCK=lockstep``: solvers ignore their wall-clock budget."""
    return os.environ.get("PICKBUS_CLOCK", "").strip().lower() == "lockstep"

class IKCode(IntEnum):
    """Outcome of an IK request."""

    OK = 0
    UNREACHABLE = 1  # outside the workspace (no solution even ignoring joint limits)
    JOINT_LIMITS = 2  # solutions exist only outside the joint limits
    MALFORMED_POSE = 3  # wrong shape, NaN/inf, or non-orthonormal rotation
    MALFORMED_SEED = 4  # wrong shape or NaN/inf
    MAX_ITERATIONS = 5  # iterative solver ran out of iterations
    TIMEOUT = 6  # time budget exhausted
    INTERNAL_ERROR = 7  # a bug: the message has the exception


class IKResult(NamedTuple):
    """Answer of :meth:`IKSolver.solve`.

    ``q`` (7,) rad: the solution when ``ok``; otherwise the solver's closest guess (inside the
    limits), or all NaN for malformed input. ``pos_err_m`` / ``rot_err_rad``: residual between
    ``FK(q)`` and the target (NaN for malformed input). ``solve_time_s``: wall time of the call.
    """

    ok: bool
    code: IKCode
    q: FloatArray
    pos_err_m: float
    rot_err_rad: float
    iterations: int
    solve_time_s: float
    message: str


class Attempt(NamedTuple):
    """What a solver's ``_solve`` found; :meth:`IKSolver.solve` turns it into an :class:`IKResult`."""

    code: IKCode
    q: FloatArray
    iterations: int
    message: str
    residual: tuple[float, float] | None = None  # (m, rad) of FK(q) if the solver computed it


def nan_q() -> FloatArray:
    """(7,) all NaN: the ``q`` of a refused request."""
    return np.full(DOF, np.nan)


class IKSolver(ABC):
    """Common interface: validation, reach pre-check, timing, residual, never-raise wrapper.

    ``pos_tol_m`` / ``rot_tol_rad``: residual a solution must reach to be ``ok``.
    ``timeout_s``: default time budget of one solve (``solve(..., timeout_s=)`` overrides).
    ``ortho_tol``: accepted max |R^T R - I| of the target rotation.
    Instances hold configuration only, so one instance may serve several threads.
    """

    name: ClassVar[str] = ""

    def __init__(self, model: PandaModel = DEFAULT_MODEL, *, pos_tol_m: float = 1e-4,
                 rot_tol_rad: float = 1e-3, timeout_s: float = 1.0, ortho_tol: float = ORTHO_TOL) -> None:
        self.model = model
        self.pos_tol_m = float(pos_tol_m)
        self.rot_tol_rad = float(rot_tol_rad)
        self.timeout_s = float(timeout_s)
        self.ortho_tol = float(ortho_tol)
        a, d = model.dh_a, model.dh_d
        self._shoulder_z = d[0]
        #: farthest the link7 origin can be from the shoulder, m (straight arm + a7 offset).
        self._reach_max = math.hypot(a[3], d[2]) + math.hypot(a[4], d[4]) + abs(a[6])

    def solve(self, T_base_tcp_target: ArrayLike, q_seed: ArrayLike, *,
              timeout_s: float | None = None) -> IKResult:
        """Joint angles (7,) rad putting the TCP at ``T_base_tcp_target`` (4, 4), near ``q_seed``.

        Never raises; see :class:`IKCode` for the failure codes. A seed outside the joint limits
        is clipped into them (not an error). ``timeout_s`` <= 0 or None: the solver default.
        """
        t0 = time.perf_counter()
        try:
            return self._solve_checked(T_base_tcp_target, q_seed, timeout_s, t0)
        except Exception as exc:  # noqa: BLE001 - the contract is "never raise"
            return IKResult(False, IKCode.INTERNAL_ERROR, nan_q(), math.nan, math.nan, 0,
                            time.perf_counter() - t0, f"internal error: {type(exc).__name__}: {exc}")

    def _fail(self, code: IKCode, msg: str, t0: float) -> IKResult:
        return IKResult(False, code, nan_q(), math.nan, math.nan, 0, time.perf_counter() - t0, msg)

    def _solve_checked(self, T_in: ArrayLike, seed_in: ArrayLike, timeout_s: float | None,
                       t0: float) -> IKResult:
        chk = check_pose(T_in, self.ortho_tol)
        if not chk.ok:
            return self._fail(IKCode.MALFORMED_POSE, chk.message, t0)
        try:
            sl = np.asarray(seed_in, dtype=np.float64).reshape(-1).tolist()
        except (TypeError, ValueError):
            return self._fail(IKCode.MALFORMED_SEED, "seed is not numeric", t0)
        if len(sl) != DOF or not all(map(math.isfinite, sl)):
            return self._fail(IKCode.MALFORMED_SEED, "seed must be 7 finite joint angles (rad)", t0)
        m = self.model
        lo, hi = m.q_lower, m.q_upper
        seed = np.array([min(max(x, lo[j]), hi[j]) for j, x in enumerate(sl)])
        T = np.asarray(T_in, dtype=np.float64)
        T_flange = T @ m.T_tcp_flange
        (_, _, zx, px), (_, _, zy, py), (_, _, zz, pz) = T_flange[:3].tolist()
        fd = m.flange_d_m
        dist = math.sqrt((px - fd * zx) ** 2 + (py - fd * zy) ** 2 + (pz - fd * zz - self._shoulder_z) ** 2)
        if dist > self._reach_max + 1e-9:
            perr, rerr = pose_error(fk_tcp(seed, m), T)
            return IKResult(False, IKCode.UNREACHABLE, seed, perr, rerr, 0, time.perf_counter() - t0,
                            f"target out of reach: link7 origin {dist:.3f} m from the shoulder "
                            f"(max {self._reach_max:.3f} m)")
        budget = self.timeout_s if timeout_s is None or timeout_s <= 0 else float(timeout_s)
        # lockstep time: no wall-clock budget (the iterations and restarts are bounded), so the same
        # request gives the same answer on any machine at any load
        att = self._solve(T, T_flange, seed, math.inf if deterministic() else t0 + budget)
        q = att.q
        ql = q.tolist()
        if not all(map(math.isfinite, ql)):
            q, att = seed, att._replace(residual=None)
        elif att.residual is None or not all(lo[j] <= x <= hi[j] for j, x in enumerate(ql)):
            q, att = np.minimum(np.maximum(q, m.lower), m.upper), att._replace(residual=None)
        perr, rerr = att.residual if att.residual is not None else pose_error(fk_tcp(q, m), T)
        code, msg = att.code, att.message
        if code == IKCode.OK and (perr > self.pos_tol_m or rerr > self.rot_tol_rad):
            code, msg = IKCode.INTERNAL_ERROR, f"solution fails its own check ({perr:.2e} m, {rerr:.2e} rad)"
        return IKResult(code == IKCode.OK, code, q, perr, rerr, att.iterations,
                        time.perf_counter() - t0, msg)

    @abstractmethod
    def _solve(self, T_tcp: FloatArray, T_flange: FloatArray, seed: FloatArray, deadline: float) -> Attempt:
        """Solve a validated request; ``seed`` is inside the limits; ``deadline`` is perf_counter()."""



def twist_error(T_cur: FloatArray, T_tgt: FloatArray) -> FloatArray:
    """Course ``displacement_and_axis`` (6,): [target - current position (m); R_cur vee(skew(R_cur^T R_tgt))
    (rad, base frame; sin of the angle times the axis)] between two poses ``T_base_tcp`` (4, 4)."""
    e = np.empty(6)
    e[:3] = T_tgt[:3, 3] - T_cur[:3, 3]
    Rc = T_cur[:3, :3]
    R = Rc.T @ T_tgt[:3, :3]
    e[3:] = Rc @ (0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]))
    return e


#: Solver registry: name -> class (construct with a PandaModel and keyword options).
SOLVERS: dict[str, type[IKSolver]] = {}

_S = TypeVar("_S", bound=type[IKSolver])


def register(name: str) -> Callable[[_S], _S]:
    """Class decorator: add a solver class to :data:`SOLVERS` under ``name`` (its ``name``)."""

    def deco(cls: _S) -> _S:
        cls.name = name
        SOLVERS[name] = cls
        return cls

    return deco


def make_solver(name: str, model: PandaModel = DEFAULT_MODEL, **options: float | int | bool) -> IKSolver:
    """Instantiate a solver by registry name; raises ConfigError naming the valid names."""
    cls = SOLVERS.get(name)
    if cls is None:
        raise ConfigError(f"unknown IK solver {name!r}; valid solvers: {', '.join(sorted(SOLVERS))}")
    return cls(model, **options)
