"""`pickbus demo --scripted`: the README's demo job end to end (separate processes, real outputs)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import cv2


def test_scripted_demo_picks_a_block_and_writes_pngs(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "demo", "--scripted", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    result = json.loads(r.stdout.strip().splitlines()[-1])
    assert result["ok"] and result["held"] and result["block"] in result["on_goal_platform"]
    for name in ("camera.png", "overview.png"):
        img = cv2.imread(str(tmp_path / name))
        assert img is not None and img.std() > 5, f"{name} missing or blank"
    assert (tmp_path / "camera.png").exists()
    camera = cv2.imread(str(tmp_path / "camera.png"))
    assert camera is not None and camera.shape == (448, 800, 3)
