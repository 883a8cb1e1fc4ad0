"""The strategy's turntable omega after a swap: its own looks against a tracker window that holds
the predecessor's frames (issue 28: a resumed predictive strategy took 0.0049 rad/s for 0.0495).

Unit level: perception's real :class:`TurntableTracker` and the strategy's
:class:`TurntableModel` fed the same synthetic detections (no process, no bus)."""

from __future__ import annotations

import math

import numpy as np

from pickbus.client.detections import Block, Frame
from services.perception.blocks import BlockEstimate
from services.perception.tracker import TurntableTracker
from services.strategy.calibration import CameraCorrection
from services.strategy.spin import OwnSpin, agree, pooled_slope
from services.strategy.turntable import TurntableModel
from pickbus.v1 import perception_pb2 as P

W = 0.0523  # rad/s, the disk
EDGE = 0.0508
CENTRE = np.array([0.0, -0.99, 0.2])  # blue base frame, disk top
Z = float(CENTRE[2]) + 0.5 * EDGE
BLOCKS = {"dynamic_2": 0.9, "dynamic_3": 1.3, "dynamic_4": 1.7}  # angle at t = 0 (rad)


def _pose(angle: float, r: float = 0.24, yaw0: float = 0.3) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = [CENTRE[0] + r * math.cos(angle), CENTRE[1] + r * math.sin(angle), Z]
    y = yaw0 + angle
    T[:3, :3] = [[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]]
    return T


def _estimate(name: str, T: np.ndarray) -> BlockEstimate:
    bid = int(name.split("_")[1])
    return BlockEstimate(bid, name, T, (bid,), ("+z",), "+z", "dynamic", 0.9, 0.3, 0.0, 0.0, True)


def _look(t0: float, rng: np.random.Generator, noise_m: float = 0.0015, n: int = 25) -> list[Frame]:
    """One arc look: ``n`` frames at 30 Hz from ``t0`` of the three blocks turning at W."""
    frames = []
    for k in range(n):
        t = t0 + k / 30.0
        blocks = []
        for name, a0 in BLOCKS.items():
            T = _pose(a0 + W * t)
            T[:2, 3] += rng.normal(0.0, noise_m, 2)
            blocks.append(Block(name, "dynamic", T, "+z", 0.9, t))
        frames.append(Frame(t, blocks))
    return frames


def _feed(tr: TurntableTracker, frames: list[Frame]) -> None:
    for f in frames:
        tr.add(f.stamp_s, [_estimate(b.name, b.T_base_block) for b in f.blocks])


def _periodic_phase(tr: TurntableTracker, still_s: float) -> float:
    """The predecessor's camera at the periodic capture pose: dynamic_1 passes, then sits still
    against the fingers at disk height for ``still_s`` s (30 Hz). Returns the end time."""
    t = 40.0
    for _ in range(30):
        tr.add(t, [_estimate("dynamic_1", _pose(1.2 + W * (t - 40.0)))])
        t += 1.0 / 30.0
    stop = _pose(1.2 + W * (t - 40.0))
    for _ in range(int(still_s * 30)):
        tr.add(t, [_estimate("dynamic_1", stop)])
        t += 1.0 / 30.0
    return t


def _msg(tr: TurntableTracker) -> P.TurntableTrack:
    st = tr.state()
    m = P.TurntableTrack(omega_rad_s=st.omega_rad_s, omega_std_rad_s=st.omega_std_rad_s)
    m.centre_base.x, m.centre_base.y, m.centre_base.z = (float(v) for v in st.centre_base)
    return m


def _model() -> TurntableModel:
    return TurntableModel(centre=CENTRE.copy())


def test_pooled_slope_is_the_common_slope_of_stretches_with_their_own_offsets() -> None:
    t = np.linspace(0.0, 0.8, 20)
    s = pooled_slope([(t, 0.3 + W * t), (t + 5.0, -2.0 + W * (t + 5.0))])
    assert s is not None and abs(s.omega - W) < 1e-12 and s.std < 1e-9 and s.stretches == 2 and s.n == 40
    assert pooled_slope([(t[:1], t[:1])]) is None  # one sighting: no slope


def test_own_spin_splits_looks_into_stretches_and_forgets_old_ones() -> None:
    spin = OwnSpin(window_s=30.0, gap_s=1.0)
    for t0, a0 in ((0.0, 0.0), (10.0, 3.0)):  # the same block in two looks, an unrelated offset
        for k in range(10):
            t = t0 + 0.05 * k
            spin.add("dynamic_1", t, a0 + W * t)
    s = spin.estimate(11.0)
    assert s is not None and s.stretches == 2 and abs(s.omega - W) < 1e-9
    assert spin.estimate(50.0) is None  # both looks older than the window


def test_agree_takes_both_sigmas_and_a_floor() -> None:
    s = pooled_slope([(np.linspace(0, 1, 10), W * np.linspace(0, 1, 10))])
    assert s is not None
    assert agree(s, W + 0.0015, 0.0) and not agree(s, 0.0049, 0.0005)


def test_a_still_block_in_the_tracker_window_pulls_its_omega_to_a_tenth() -> None:
    """The root cause, reproduced on perception's own tracker: 5 s of a block held still at disk
    height (periodic capture pose) in the 60 s window, then the successor's first arc look."""
    rng = np.random.default_rng(1)
    tr = TurntableTracker(CENTRE, EDGE)
    t_end = _periodic_phase(tr, still_s=5.0)
    _feed(tr, _look(t_end + 45.0, rng))
    st = tr.state()
    assert st.ok and st.omega_rad_s < 0.2 * W and st.omega_std_rad_s < 0.01, st


def test_resumed_model_is_as_good_as_a_fresh_one_within_one_look() -> None:
    rng = np.random.default_rng(2)
    corr = CameraCorrection()
    T_bc = np.eye(4)
    # fresh: the tracker saw only this strategy's first look
    fresh_tr = TurntableTracker(CENTRE, EDGE)
    look = _look(100.0, rng)
    _feed(fresh_tr, look)
    fresh = _model()
    fresh.add_frames(look, corr, T_bc, float(CENTRE[2]), EDGE)
    assert fresh.take_track(_msg(fresh_tr), corr, T_bc, look[-1].stamp_s)
    assert fresh.omega_source == "track" and fresh.rejected_tracks == 0
    # resumed after a periodic predecessor: the tracker's window holds its still block
    stale_tr = TurntableTracker(CENTRE, EDGE)
    t_end = _periodic_phase(stale_tr, still_s=5.0)
    look2 = _look(t_end + 45.0, rng)
    _feed(stale_tr, look2)
    resumed = _model()
    resumed.add_frames(look2, corr, T_bc, float(CENTRE[2]), EDGE)
    assert resumed.take_track(_msg(stale_tr), corr, T_bc, look2[-1].stamp_s)
    assert resumed.omega_source == "own looks" and resumed.rejected_tracks == 1
    assert fresh.omega is not None and resumed.omega is not None
    err_fresh, err_resumed = abs(fresh.omega - W), abs(resumed.omega - W)
    assert err_resumed <= err_fresh + 0.003 and err_resumed < 0.1 * W, (fresh.omega, resumed.omega)


def test_model_takes_the_track_again_once_it_agrees() -> None:
    rng = np.random.default_rng(3)
    corr = CameraCorrection()
    m = _model()
    look = _look(100.0, rng)
    m.add_frames(look, corr, np.eye(4), float(CENTRE[2]), EDGE)
    bad = P.TurntableTrack(omega_rad_s=0.0049, omega_std_rad_s=0.0005)
    assert m.take_track(bad, corr, np.eye(4), 101.0) and m.omega_source == "own looks"
    good = P.TurntableTrack(omega_rad_s=0.0521, omega_std_rad_s=0.001)
    good.centre_base.x, good.centre_base.y, good.centre_base.z = (float(v) for v in CENTRE)
    assert m.take_track(good, corr, np.eye(4), 104.0) and m.omega_source == "track" and m.omega == 0.0521
