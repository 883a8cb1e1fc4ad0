"""Sim realism (``pickbus sim --realism``) in process, no bus and no physics stepped: a straight
edge comes out curved by the typical lens distortion and straight again once undistorted with the
published coefficients; the dropped-frame rate and the in-order delivery; ``off`` changes nothing
in a freshly loaded cell. Each effect in what the services receive from a real sim, and the
world's variations over 5 s of physics: tests/bus/test_realism.py."""

from __future__ import annotations

from typing import Iterator

import cv2
import numpy as np
import pytest

from bridge.sim.physics import SimCell
from bridge.sim.realism import rng_for, scaled
from bridge.sim.realism.camera import CameraEffects
from bridge.sim.realism.sim import SimRealism
from pickbus.world.config import load_world

WORLD = load_world()
ARM = "blue"


@pytest.fixture
def cell() -> Iterator[SimCell]:
    c = SimCell(WORLD, seed=4, teams=(ARM,), camera=False)
    try:
        yield c
    finally:
        c.close()


def test_a_straight_edge_shows_the_distortion_and_undistorts_straight() -> None:
    """A horizontal dark/bright edge near the top of the frame comes out bowed by the typical lens
    (barrel: its ends ~3 px lower than its middle); undistorting with the published coefficients
    straightens it (what perception's PnP does with them)."""
    w, h = WORLD.camera.width, WORLD.camera.height
    f = WORLD.camera_fx
    K = (f, f, (w - 1) / 2, (h - 1) / 2, w, h)
    cfg = scaled(WORLD.realism, "typical").camera
    img = np.full((h, w, 3), 200, np.uint8)
    img[:30] = 30
    cam = CameraEffects(cfg, K, rng_for(0, "edge"))
    out = np.asarray(cv2.imdecode(np.frombuffer(cam.encode(cam.apply(img, 0.0)), np.uint8), cv2.IMREAD_GRAYSCALE),
                     np.uint8)

    def edge_rows(g: np.ndarray) -> np.ndarray:
        cols = np.arange(40, w - 40, 20)
        rows = []
        for c in cols:
            col = cv2.GaussianBlur(g.astype(np.float32), (5, 5), 0)[:, c]
            rows.append(float(np.argmax(np.diff(col[5:150])) + 5.5))
        return np.array(rows)

    bowed = edge_rows(out)
    assert bowed.max() - bowed.min() >= 2.5, bowed
    Km = np.array([[f, 0, K[2]], [0, f, K[3]], [0, 0, 1.0]])
    straight = edge_rows(np.asarray(cv2.undistort(out, Km, np.asarray(cam.distortion)), np.uint8))
    assert straight.max() - straight.min() <= 1.5, straight
    off = CameraEffects(scaled(WORLD.realism, "off").camera, K, rng_for(0, "edge"))
    assert not off.active and np.array_equal(off.apply(img, 0.0), img)


def test_dropped_frames_and_in_order_delivery() -> None:
    cfg = scaled(WORLD.realism, "typical").camera
    cam = CameraEffects(cfg, (494.0, 494.0, 399.5, 223.5, 800, 448), rng_for(1, "drops"))
    times = [cam.delivery_time(i / 30) for i in range(6000)]
    dropped = sum(t is None for t in times) / len(times)
    assert 0.5 * cfg.drop_probability <= dropped <= 2 * cfg.drop_probability
    got = [t for t in times if t is not None]
    assert got == sorted(got)


def test_off_changes_nothing(cell: SimCell) -> None:
    fric0 = np.array(cell.model.geom_friction[cell.index.block_geom, 0])
    r = SimRealism(cell, WORLD, 4, "off", (ARM,))
    assert not r.on and r.drift is None and r.robot(ARM) is None
    assert np.array_equal(cell.model.geom_friction[cell.index.block_geom, 0], fric0)
