"""Camera calibration files (:func:`pickbus.calibration.read_calibration`): the plain, ROS, OpenCV
and perception formats read the same intrinsics and distortion, bad ones are refused. ``pickbus
camera`` on the bus: tests/bus/test_camera.py."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from pickbus.calibration import read_calibration
from pickbus.errors import ConfigError
from pickbus.world.config import WorldConfig, load_world


@pytest.fixture(scope="module")
def world() -> WorldConfig:
    return load_world()


def test_calibration_formats_and_refusals(tmp_path: Path, world: WorldConfig) -> None:
    K = [[500.0, 0, 399.5], [0, 501.0, 223.5], [0, 0, 1]]
    plain = tmp_path / "plain.yaml"
    plain.write_text(f"width: 800\nheight: 448\ncamera_matrix: {K}\ndist_coeffs: [-0.1, 0.01, 0, 0, 0]\n")
    ros = tmp_path / "ros.yaml"
    ros.write_text("image_width: 800\nimage_height: 448\ncamera_name: wrist\ndistortion_model: plumb_bob\n"
                   "camera_matrix: {rows: 3, cols: 3, data: [500, 0, 399.5, 0, 501, 223.5, 0, 0, 1]}\n"
                   "distortion_coefficients: {rows: 1, cols: 5, data: [-0.1, 0.01, 0, 0, 0]}\n")
    fs_path = tmp_path / "opencv.yaml"
    fs = cv2.FileStorage(str(fs_path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 800)
    fs.write("image_height", 448)
    fs.write("camera_matrix", np.asarray(K))
    fs.write("dist_coeffs", np.asarray([[-0.1, 0.01, 0, 0, 0]]))
    fs.write("T_ee_camera", np.asarray(world.T_ee_camera, float))
    fs.release()
    pj = tmp_path / "perception.json"
    pj.write_text('{"intrinsics": {"width": 800, "height": 448, "fx": 500, "fy": 501, "cx": 399.5, "cy": 223.5, '
                  '"distortion": [-0.1, 0.01, 0, 0, 0]}}')
    for p in (plain, ros, fs_path, pj):
        c = read_calibration(p).intrinsics
        assert c is not None, p
        assert (c.width, c.height, c.fx, c.fy, c.cx, c.cy) == (800, 448, 500.0, 501.0, 399.5, 223.5), p
        assert np.allclose(c.distortion, [-0.1, 0.01, 0, 0, 0]), p
    T = read_calibration(fs_path).T_ee_camera
    assert T is not None and np.allclose(T, world.T_ee_camera)
    bad = {
        "unknown": f"width: 800\nheight: 448\ncamera_matrix: {K}\nfocal: 3\n",
        "skew": "width: 800\nheight: 448\ncamera_matrix: [[500, 2, 399.5], [0, 500, 223.5], [0, 0, 1]]\n",
        "distortion": f"width: 800\nheight: 448\ncamera_matrix: {K}\ndist_coeffs: [0.1, 0.2, 0.3]\n",
        "centre": "width: 800\nheight: 448\ncamera_matrix: [[500, 0, 900], [0, 500, 223.5], [0, 0, 1]]\n",
        "size": f"camera_matrix: {K}\n",
        "rigid": f"width: 800\nheight: 448\ncamera_matrix: {K}\nT_ee_camera: {(2 * np.eye(4)).tolist()}\n",
    }
    for name, text in bad.items():
        p = tmp_path / f"bad-{name}.yaml"
        p.write_text(text)
        with pytest.raises(ConfigError):
            read_calibration(p)
