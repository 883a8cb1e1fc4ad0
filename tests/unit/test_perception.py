"""Perception's parts that need no image: the calibration file, the joint-state history
(interpolation and refusals), the upright snap and yaw helpers, and no perception module but the
benchmark reading sim truth. Detections from rendered sim images and the running service:
tests/bus/test_perception.py."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from pickbus.geometry import grasp_yaw, snap_upright, tilt_rad, up_face, yaw_error_mod90
from services.perception.service import CameraCalibration
from services.perception.state_buffer import JointStateBuffer
from pickbus.world.config import WorldConfig, load_world

PKG = Path(__file__).resolve().parents[2] / "services" / "perception"


@pytest.fixture(scope="module")
def world() -> WorldConfig:
    return load_world()


def test_calibration_file(tmp_path: Path, world: WorldConfig) -> None:
    p = tmp_path / "cal.yaml"
    p.write_text("intrinsics: {width: 640, height: 480, fx: 612.0, fy: 611.0, cx: 320.5, cy: 240.2}\n"
                 "T_ee_camera: [[0,-1,0,0.05],[1,0,0,0],[0,0,1,-0.05],[0,0,0,1]]\n")
    c = CameraCalibration.from_file(p, world)
    assert c.intrinsics is not None and c.intrinsics.fx == 612.0 and c.expected_size == (640, 480)
    assert c.T_ee_camera[2, 3] == pytest.approx(-0.05)
    p.write_text("T_ee_camera: [[1,1,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n")
    with pytest.raises(Exception, match="rigid"):
        CameraCalibration.from_file(p, world)
    p.write_text("lens: 3\n")
    with pytest.raises(Exception, match="unknown key"):
        CameraCalibration.from_file(p, world)


def test_joint_state_buffer_interpolates_and_refuses() -> None:
    b = JointStateBuffer(dof=2, capacity=8, max_extrapolation_s=0.01, max_gap_s=0.1)
    assert b.at(0).reason == "no_joint_state"
    for i in range(10):  # wraps the ring
        assert b.add(i * 2_000_000, [i, -i])
    r = b.at(15_000_000)  # between 14 and 16 ms
    assert r.ok and r.interpolated and r.q is not None and np.allclose(r.q, [7.5, -7.5])
    assert b.at(0).ok and b.at(-10_000_000).reason == "joint_state_too_old"  # oldest kept: 4 ms
    assert b.at(18_000_000 + 5_000_000).ok  # held within 10 ms
    assert b.at(18_000_000 + 50_000_000).reason == "joint_state_not_yet"
    assert not b.add(1_000_000 * 17, [0, 0]) and b.out_of_order == 1
    assert not b.add(20_000_000, [math.nan, 0]) and b.bad_samples == 1
    b.add(300_000_000, [100, 100])
    assert b.at(200_000_000).reason == "joint_state_gap"
    b.add(2_000_000_000, [0, 0])
    b.add(1, [0, 0])  # time went back by > 1 s: a restarted clock clears the history
    assert b.resets == 1 and len(b) == 1


def test_upright_snap_and_yaw_helpers() -> None:
    from pickbus.world.layout import rot_from_rpy

    R = rot_from_rpy(math.pi / 2, 0.0, 0.3)
    assert up_face(R) == "+y" and tilt_rad(R) < 1e-6
    tilted = rot_from_rpy(math.pi / 2 + 0.05, 0.03, 0.3)
    S = snap_upright(tilted)
    assert tilt_rad(S) < 1e-6 and np.allclose(S @ S.T, np.eye(3))
    assert math.degrees(yaw_error_mod90(S, R)) < 3.5
    assert abs(grasp_yaw(rot_from_rpy(0, 0, 0.3 + math.pi / 2)) - 0.3) < 1e-9


def _code_tokens(path: Path) -> set[str]:
    """Names, attributes, imports and non-docstring string constants of a module."""
    import ast

    tree = ast.parse(path.read_text())
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant):
                docs.add(id(first.value))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Name):
            out.add(node.id)
        elif isinstance(node, ast.Attribute):
            out.add(node.attr)
        elif isinstance(node, ast.alias):
            out.add(node.name)
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            out.add(node.value)
    return out


def test_perception_never_reads_truth() -> None:
    """Only the benchmark may read sim truth: no other perception module refers to it in code."""
    for f in PKG.glob("*.py"):
        if f.name == "bench.py":
            continue
        for tok in _code_tokens(f):
            for needle in ("sim_truth", "SimTruth", "sim/truth", "sim_pb2", "truth", "physics"):
                assert needle not in tok, f"{f.name} refers to {tok!r}"
