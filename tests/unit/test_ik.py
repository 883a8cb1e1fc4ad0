"""IK: round trips for both solvers, joint limits, error codes, registry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pickbus.errors import ConfigError
from pickbus.kin.fk import fk_flange, fk_tcp
from pickbus.geometry import FloatArray
from pickbus.kin.ik import (
    SOLVERS,
    BaselineIK,
    IKCode,
    IKSolver,
    ProductionIK,
    analytic_ik,
    make_solver,
    register,
)
from pickbus.kin.ik.base import Attempt
from pickbus.kin.panda import PandaModel
from pickbus.kin.poses import pose_error, top_down_pose

MODEL = PandaModel()


def _targets(n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """(T_base_tcp of a random in-limits configuration, a seed 0.3 rad away from it)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        q = rng.uniform(MODEL.lower + 0.1, MODEL.upper - 0.1)
        out.append((fk_tcp(q), np.clip(q + rng.normal(0, 0.3, 7), MODEL.lower, MODEL.upper)))
    return out


def _assert_solution(T: np.ndarray, q: np.ndarray, pos_tol: float, rot_tol: float) -> None:
    assert np.all(q >= MODEL.lower) and np.all(q <= MODEL.upper), q
    perr, rerr = pose_error(fk_tcp(q), T)
    assert perr <= pos_tol and rerr <= rot_tol, (perr, rerr)


def test_analytic_ik_recovers_every_configuration() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        q = rng.uniform(MODEL.lower, MODEL.upper)
        Q = analytic_ik(fk_flange(q), np.array([q[6]]), q[0])[0]
        ok = np.all(np.isfinite(Q), axis=1)
        assert np.min(np.abs(Q[ok] - q).max(axis=1)) < 1e-8
        for cand in Q[ok]:  # every branch is an exact solution of the same flange pose
            perr, rerr = pose_error(fk_flange(cand), fk_flange(q))
            assert perr < 1e-9 and rerr < 1e-9


def test_production_round_trips() -> None:
    ik = ProductionIK()
    for T, seed in _targets(200, 1):
        r = ik.solve(T, seed)
        assert r.ok and r.code == IKCode.OK, r.message
        _assert_solution(T, r.q, 1e-6, 1e-5)
        assert r.pos_err_m <= 1e-6 and r.solve_time_s > 0


def test_production_returns_the_seed_when_it_solves() -> None:
    q = np.array([0.2, 0.1, -0.1, -1.9, 0.05, 2.0, 0.6])
    r = ProductionIK().solve(fk_tcp(q), q)
    assert r.ok and np.abs(r.q - q).max() < 1e-3


def test_baseline_round_trips() -> None:
    ik = BaselineIK(timeout_s=120.0)  # the step rule ends each solve, not the wall clock of a busy machine
    n_ok = 0
    for T, seed in _targets(40, 2):
        r = ik.solve(T, seed)
        if r.ok:
            n_ok += 1
            _assert_solution(T, r.q, 1e-4, 1e-3)
        else:  # a gradient method may stall; it must say so with a failure code, inside limits
            assert r.code in (IKCode.MAX_ITERATIONS, IKCode.JOINT_LIMITS, IKCode.UNREACHABLE)
            assert np.all(r.q >= MODEL.lower) and np.all(r.q <= MODEL.upper)
    assert n_ok >= 30


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_top_down_grasps(name: str) -> None:
    ik = make_solver(name)
    for x, y, z, yaw in [(0.562, 0.169, 0.225, 0.3), (0.562, -0.169, 0.4, -0.6), (0.45, 0.0, 0.3, 0.0)]:
        T = top_down_pose(x, y, z, yaw)
        r = ik.solve(T, MODEL.neutral)
        assert r.ok, r.message
        _assert_solution(T, r.q, 1e-4, 1e-3)


@pytest.mark.parametrize("name", sorted(SOLVERS))
def test_error_codes(name: str) -> None:
    ik = make_solver(name)
    far = top_down_pose(1.5, 0.0, 0.3)
    r = ik.solve(far, MODEL.neutral)
    assert not r.ok and r.code == IKCode.UNREACHABLE
    T = top_down_pose(0.5, 0.0, 0.3)
    nan = T.copy()
    nan[0, 3] = np.nan
    assert ik.solve(nan, MODEL.neutral).code == IKCode.MALFORMED_POSE
    inf = T.copy()
    inf[1, 1] = np.inf
    assert ik.solve(inf, MODEL.neutral).code == IKCode.MALFORMED_POSE
    skew = T.copy()
    skew[:3, :3] = skew[:3, :3] @ np.array([[1, 0.2, 0], [0, 1, 0], [0, 0, 1]])
    res = ik.solve(skew, MODEL.neutral)
    assert res.code == IKCode.MALFORMED_POSE and "orthonormal" in res.message
    assert ik.solve(np.eye(3), MODEL.neutral).code == IKCode.MALFORMED_POSE
    assert ik.solve("x", MODEL.neutral).code == IKCode.MALFORMED_POSE
    assert ik.solve(T, np.zeros(6)).code == IKCode.MALFORMED_SEED
    assert ik.solve(T, [np.nan] * 7).code == IKCode.MALFORMED_SEED
    assert ik.solve(T, None).code == IKCode.MALFORMED_SEED  # type: ignore[arg-type]
    # a seed outside the limits is clipped, not refused
    assert ik.solve(T, MODEL.upper + 1.0).code != IKCode.MALFORMED_SEED
    assert ik.solve(T, MODEL.neutral + np.array([0, 0, 0, 0, 0, 0, 9.0])).ok


def test_joint_limited_pose_is_joint_limits_not_unreachable() -> None:
    """Within the arm's geometric reach but only outside the joint limits: the TCP pointing
    down at the base origin, inside the robot's own base."""
    r = ProductionIK().solve(top_down_pose(0.0, 0.0, 0.0, 0.0), MODEL.neutral)
    assert not r.ok and r.code == IKCode.JOINT_LIMITS, r
    assert np.all(r.q >= MODEL.lower) and np.all(r.q <= MODEL.upper)


def test_timeout_and_limits_strict() -> None:
    ik = BaselineIK(max_steps=10_000, timeout_s=0.002)
    r = ik.solve(top_down_pose(0.0, -0.79, 0.225, 1.0), MODEL.neutral)
    assert r.code in (IKCode.TIMEOUT, IKCode.OK, IKCode.UNREACHABLE, IKCode.JOINT_LIMITS)
    rng = np.random.default_rng(5)
    prod = ProductionIK()
    for _ in range(100):  # random poses near the workspace boundary: never outside the limits
        T = top_down_pose(rng.uniform(-0.8, 0.8), rng.uniform(-0.8, 0.8), rng.uniform(0.0, 0.9),
                          rng.uniform(0, 2 * math.pi))
        r = prod.solve(T, MODEL.neutral)
        assert np.all(r.q >= MODEL.lower) and np.all(r.q <= MODEL.upper)
        if r.ok:
            _assert_solution(T, r.q, 1e-6, 1e-5)


def test_fixed_q7_solution_is_continuous() -> None:
    ik = ProductionIK()
    q = ik.solve(top_down_pose(0.55, 0.1, 0.35, 0.2), MODEL.neutral).q
    for z in np.linspace(0.35, 0.22, 14):
        r = ik.solve_fixed_q7(top_down_pose(0.55, 0.1, float(z), 0.2), float(q[6]), q)
        assert r.ok and abs(r.q[6] - q[6]) < 1e-12 and np.abs(r.q - q).max() < 0.1
        q = r.q


def test_registry() -> None:
    assert set(SOLVERS) == {"baseline", "production"}
    for name, cls in SOLVERS.items():
        s = make_solver(name)
        assert isinstance(s, IKSolver) and isinstance(s, cls) and s.name == name
    with pytest.raises(ConfigError, match="baseline, production"):
        make_solver("magic")


def test_a_registered_solver_is_built_by_name() -> None:
    """A solver class registered under a name is what make_solver builds for that name (the
    kinematics service builds one of each registered name); the common wrapper still checks its
    answer against the target."""

    @register("seed-echo")
    class SeedEcho(IKSolver):
        """Answers the seed unchanged (right only when the seed already reaches the target)."""

        def _solve(self, T_tcp: FloatArray, T_flange: FloatArray, seed: FloatArray, deadline: float) -> Attempt:
            return Attempt(IKCode.OK, seed, 0, "")

    try:
        ik = make_solver("seed-echo")
        assert isinstance(ik, SeedEcho) and ik.name == "seed-echo"
        assert ik.solve(fk_tcp(MODEL.neutral), MODEL.neutral).ok
        wrong = ik.solve(top_down_pose(0.5, 0.1, 0.3), MODEL.neutral)
        assert wrong.code == IKCode.INTERNAL_ERROR and "fails its own check" in wrong.message
    finally:
        SOLVERS.pop("seed-echo")
    with pytest.raises(ConfigError):
        make_solver("seed-echo")
