"""Turntable tracker: angular velocity and centre from synthetic detections, 2 s-ahead prediction
within 1 cm, and what it refuses. From rendered sim images at a non-nominal speed:
tests/bus/test_turntable_tracker.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.perception.blocks import BlockEstimate
from services.perception.tracker import TurntableTracker
from pickbus.world.config import BlockKind

EDGE = 0.0508
CENTRE = np.array([0.0, -0.99, 0.2])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _est(block_id: int, p: np.ndarray, yaw: float, *, kind: BlockKind = "dynamic", up: str = "+z",
         snapped: bool = True) -> BlockEstimate:
    T = np.eye(4)
    T[:3, :3] = _rz(yaw)
    T[:3, 3] = p
    return BlockEstimate(block_id, f"dynamic_{block_id - 8}", T, (100,), ("+z",), up, kind,
                         0.9, 0.1, 0.0, 0.0, snapped)


def _synthetic(omega: float, centre: np.ndarray, t: float, k: int, rng: np.random.Generator | None,
               noise_m: float = 0.001, noise_rad: float = 0.005) -> BlockEstimate:
    """Block k (8 on the disk at radius 0.24 m) at time t for a table turning at omega."""
    a0 = 2 * math.pi / 8 * k - math.pi / 2
    a = a0 + omega * t
    p = centre + [0.24 * math.cos(a), 0.24 * math.sin(a), EDGE / 2]
    yaw = 0.3 * k + omega * t
    if rng is not None:
        p = p + rng.normal(0, noise_m, 3) * [1, 1, 0.3]
        yaw += float(rng.normal(0, noise_rad))
    return _est(8 + k, p, yaw)


@pytest.mark.parametrize("omega", [0.03, -0.06, 0.09])
def test_synthetic_omega_centre_and_prediction(omega: float) -> None:
    rng = np.random.default_rng(7)
    true_centre = CENTRE + [0.008, -0.006, 0.0]  # the real disk is off its nominal place
    tr = TurntableTracker(CENTRE, EDGE)
    t = 0.0
    while t <= 3.0 + 1e-9:  # three blocks in view, 15 Hz, 3 s
        tr.add(t, [_synthetic(omega, true_centre, t, k, rng) for k in (0, 1, 7)])
        t += 1 / 15
    st = tr.state()
    assert st.ok, st.reason
    assert abs(st.omega_rad_s - omega) / abs(omega) < 0.05
    assert st.omega_std_rad_s < 0.01
    # the centre is only observable through rotation: over a short arc it stays near its prior
    assert np.linalg.norm(st.centre_base[:2] - true_centre[:2]) < 0.015
    assert set(st.blocks) == {"dynamic_0", "dynamic_1", "dynamic_7"}
    for k in (0, 1, 7):
        p = tr.predict(8 + k, st.t_ref_s + 2.0)
        assert p.ok, p.reason
        truth = _synthetic(omega, true_centre, st.t_ref_s + 2.0, k, None)
        assert np.linalg.norm(p.T_base_block[:3, 3] - truth.position) < 0.01
        Tt = truth.T_base_block
        yaw_err = math.remainder(math.atan2(p.T_base_block[1, 0], p.T_base_block[0, 0])
                                 - math.atan2(Tt[1, 0], Tt[0, 0]), 2 * math.pi)
        assert abs(yaw_err) < math.radians(2)
        assert p.covariance.shape == (6, 6) and 0 < p.covariance[0, 0] < 1e-4 and p.confidence > 0.5


def test_block_seen_again_after_a_gap() -> None:
    """A block that left the view for 40 s is predicted from the common omega, not its own history;
    over the long arc the (off-nominal) centre is found."""
    rng = np.random.default_rng(1)
    omega = 0.05
    centre = CENTRE + [-0.007, 0.009, 0.0]
    tr = TurntableTracker(CENTRE, EDGE)
    for i in range(45):
        t = i / 15
        tr.add(t, [_synthetic(omega, centre, t, 0, rng), _synthetic(omega, centre, t, 1, rng)])
    for i in range(45):
        t = 40.0 + i / 15
        tr.add(t, [_synthetic(omega, centre, t, 2, rng)])
    st = tr.state()
    assert st.ok and abs(st.omega_rad_s - omega) / omega < 0.01
    assert np.linalg.norm(st.centre_base[:2] - centre[:2]) < 0.003
    p = tr.predict(8, 45.0)  # block 0 last seen 42 s before
    truth = _synthetic(omega, centre, 45.0, 0, None)
    assert p.ok and p.age_s > 40 and np.linalg.norm(p.T_base_block[:3, 3] - truth.position) < 0.01


def test_refusals_and_ignored_detections() -> None:
    tr = TurntableTracker(CENTRE, EDGE)
    p = tr.predict(8, 1.0)
    assert not p.ok and "not tracked yet" in p.reason
    tr.add(0.0, [_synthetic(0.05, CENTRE, 0.0, 0, None)])
    assert not tr.state().ok and "too little data" in tr.state().reason
    lifted = _synthetic(0.05, CENTRE, 0.1, 1, None)
    lifted.T_base_block[2, 3] += 0.05  # held above the disk
    static = _est(4, CENTRE + [0.5, 1.0, EDGE / 2], 0.0, kind="static")
    tumbling = _est(9, CENTRE + [0.1, 0.2, EDGE / 2], 0.0, snapped=False)
    assert tr.add(0.1, [lifted, static, tumbling]) == 0 and tr.ignored == 3
    for i in range(1, 20):
        tr.add(i / 10, [_synthetic(0.05, CENTRE, i / 10, 0, None)])
    assert tr.state().ok
    p = tr.predict(12, 3.0)
    assert not p.ok and "not tracked" in p.reason and "dynamic_0" in p.reason
    tr.add(0.0, [_synthetic(0.05, CENTRE, 0.0, 0, None)])  # the clock restarted: start over
    assert not tr.state().ok
