"""Turntable tracker on rendered images of the turning table (an in-process sim, perception's own
pipeline): at a non-nominal speed, omega within 5 % after 3 s, each tracked block 2 s ahead within
1 cm. On synthetic detections: tests/unit/test_turntable_tracker.py."""

from __future__ import annotations

import math

import numpy as np

from services.perception.service import PerceptionPipeline
from services.perception.tracker import TurntableTracker
from pickbus.testing.sim_rig import SimRig, grey
from pickbus.world.config import load_world

EDGE = 0.0508


def test_sim_prediction_two_seconds_ahead_within_1cm() -> None:
    """Rendered images of the turning table at a non-nominal speed: omega within 5 % after 3 s, and
    each tracked block's pose predicted 2 s ahead is within 1 cm of where it then is."""
    speed = 0.07
    world = load_world(overrides={"turntable": {"speed": speed}})
    rig = SimRig(world, 4, "blue")
    try:
        pipe = PerceptionPipeline(world, "blue")
        c = pipe.fuser.turntable_centre_base
        T = rig.tcp_pose(c[0], c[1] + 0.24, world.turntable.top_z + EDGE / 2 + 0.25, -math.pi / 2, True)
        assert rig.move(T)
        tr = TurntableTracker(c, world.blocks.edge)
        cell = rig.cell
        t0 = cell.time
        while cell.time - t0 < 3.0:
            res = pipe.process_grey(grey(cell.render_camera("blue")), rig.K, rig.arm.q(), int(round(cell.time * 1e9)))
            tr.add(cell.time, res.blocks)
            cell.step(50)  # 10 Hz
        st = tr.state()
        assert st.ok, st.reason
        true = cell.turntable_speed()
        assert abs(st.omega_rad_s - true) / true < 0.05
        ids = [b.block_id for _, b in tr.tracked()]
        assert len(ids) >= 2
        t_pred = cell.time + 2.0
        preds = {b: tr.predict(b, t_pred) for b in ids}
        cell.step(int(round(2.0 / cell.timestep)))
        truth = rig.truth_base()
        for b, p in preds.items():
            assert p.ok, p.reason
            err = float(np.linalg.norm(p.T_base_block[:3, 3] - truth[b][:3, 3]))
            assert err < 0.01, f"{p.name}: {err * 1e3:.1f} mm"
    finally:
        rig.close()
