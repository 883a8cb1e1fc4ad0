"""FK against MuJoCo's Menagerie Panda, Jacobian against finite differences, pose helpers."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from pickbus.assets import panda_model_dir
from pickbus.errors import AssetError
from pickbus.geometry import matrix_from_quat, quat_from_matrix, rot_z, wrap_grasp_yaw
from pickbus.kin.fk import FLANGE, FRAME_NAMES, TCP, fk_and_jacobian, fk_frames, fk_tcp, jacobian
from pickbus.kin.panda import PandaModel
from pickbus.kin.poses import PoseIssue, R_DOWN, base_to_world, check_pose, pose_error, top_down_pose, world_to_base

MODEL = PandaModel()
POS_TOL = 1e-3  # m
ROT_TOL = math.radians(0.1)


def _rand_q(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.uniform(MODEL.lower, MODEL.upper, (n, 7))


@pytest.fixture(scope="module")
def mj() -> tuple[mujoco.MjModel, mujoco.MjData]:
    try:
        path = panda_model_dir() / "panda.xml"
    except AssetError as exc:
        pytest.skip(str(exc))
    m = mujoco.MjModel.from_xml_path(str(path))
    return m, mujoco.MjData(m)


def test_fk_matches_mujoco_links_and_hand(mj: tuple[mujoco.MjModel, mujoco.MjData]) -> None:
    """link_i bodies are the DH frames; the ``hand`` body is the flange (0.107 past link7)
    rotated by -pi/4, i.e. it has the TCP's orientation, 0.1034 behind the TCP."""
    m, d = mj
    rng = np.random.default_rng(0)
    for q in _rand_q(rng, 50):
        d.qpos[:7] = q
        mujoco.mj_kinematics(m, d)
        F = fk_frames(q)
        for i in range(7):
            b = m.body(f"link{i + 1}").id
            T_mj = np.eye(4)
            T_mj[:3, :3], T_mj[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
            perr, rerr = pose_error(F[i], T_mj)
            assert perr < POS_TOL and rerr < ROT_TOL, (i, perr, rerr)
        b = m.body("hand").id
        T_hand = np.eye(4)
        T_hand[:3, :3], T_hand[:3, 3] = d.xmat[b].reshape(3, 3), d.xpos[b]
        T_flange_rot = F[FLANGE].copy()
        T_flange_rot[:3, :3] = F[FLANGE, :3, :3] @ rot_z(-math.pi / 4)
        perr, rerr = pose_error(T_flange_rot, T_hand)
        assert perr < POS_TOL and rerr < ROT_TOL
        # the TCP is 0.1034 along the hand z, same orientation
        assert np.allclose(F[TCP, :3, 3], T_hand[:3, 3] + 0.1034 * T_hand[:3, 2], atol=1e-9)
        assert rotation_close(F[TCP, :3, :3], T_hand[:3, :3])


def rotation_close(Ra: np.ndarray, Rb: np.ndarray, tol: float = 1e-7) -> bool:
    return bool(np.abs(Ra - Rb).max() < tol)


def test_fk_shapes_batch_and_neutral() -> None:
    q = _rand_q(np.random.default_rng(1), 20)
    F = fk_frames(q)
    assert F.shape == (20, 9, 4, 4) and len(FRAME_NAMES) == 9
    for k in range(20):
        assert np.allclose(F[k], fk_frames(q[k]), atol=1e-12)
        assert np.allclose(fk_tcp(q[k]), F[k, TCP], atol=1e-12)  # scalar fast path == numpy path
    T = fk_tcp(MODEL.neutral)
    assert np.allclose(T[:3, :3], R_DOWN, atol=2e-3)  # the neutral TCP points down, x along base x
    assert T[2, 3] == pytest.approx(0.487, abs=2e-3)
    with pytest.raises(ValueError):
        fk_frames(np.zeros(6))


def test_jacobian_matches_finite_differences() -> None:
    rng = np.random.default_rng(2)
    h = 1e-6
    for q in _rand_q(rng, 30):
        J = jacobian(q)
        T0 = fk_tcp(q)
        J_fd = np.zeros((6, 7))
        for j in range(7):
            dq = np.zeros(7)
            dq[j] = h
            Tp, Tm = fk_tcp(q + dq), fk_tcp(q - dq)
            J_fd[:3, j] = (Tp[:3, 3] - Tm[:3, 3]) / (2 * h)
            dR = (Tp[:3, :3] - Tm[:3, :3]) / (2 * h) @ T0[:3, :3].T  # skew(omega)
            J_fd[3:, j] = [dR[2, 1], dR[0, 2], dR[1, 0]]
        assert np.abs(J - J_fd).max() < 1e-6
    Tb, Jb = fk_and_jacobian(_rand_q(rng, 5))
    assert Tb.shape == (5, 4, 4) and Jb.shape == (5, 6, 7)


def test_pose_helpers() -> None:
    T = top_down_pose(0.5, -0.1, 0.3, 0.7)
    assert np.allclose(T[:3, 2], [0, 0, -1]) and np.allclose(T[:3, 3], [0.5, -0.1, 0.3])
    assert np.allclose(T[:3, :3], rot_z(0.7) @ R_DOWN)
    for theta in np.linspace(-7, 7, 57):
        w = wrap_grasp_yaw(float(theta))
        assert -math.pi / 4 - 1e-12 <= w < math.pi / 4 + 1e-12
        k = (theta - w) / (math.pi / 2)
        assert abs(k - round(k)) < 1e-9  # same square block edges
    base = (0.0, 0.99, 0.0)
    Tw = top_down_pose(0.562, 1.159, 0.225)
    Tb = world_to_base(Tw, base)
    assert np.allclose(Tb[:3, 3], [0.562, 0.169, 0.225])
    assert np.allclose(base_to_world(Tb, base), Tw)
    R = rot_z(0.3) @ R_DOWN
    assert np.allclose(matrix_from_quat(quat_from_matrix(R)), R)


def test_check_pose_codes() -> None:
    T = top_down_pose(0.5, 0.0, 0.3)
    assert check_pose(T).ok
    assert check_pose(np.eye(3)).issue == PoseIssue.WRONG_SHAPE
    assert check_pose("nope").issue == PoseIssue.WRONG_SHAPE
    bad = T.copy()
    bad[0, 0] = np.nan
    assert check_pose(bad).issue == PoseIssue.NOT_FINITE
    bad = T.copy()
    bad[:3, :3] *= 1.01
    assert check_pose(bad).issue == PoseIssue.NON_ORTHONORMAL
    mirror = T.copy()
    mirror[:3, 0] *= -1  # det -1
    assert check_pose(mirror).issue == PoseIssue.NON_ORTHONORMAL


def test_model_from_world_matches_defaults() -> None:
    pytest.importorskip("pickbus.world.config")
    from pickbus.world.config import load_world

    assert PandaModel.from_world(load_world()) == PandaModel()
    assert PandaModel.from_world(None) == PandaModel()
