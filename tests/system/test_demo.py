"""`pickbus demo --scripted`: the README's demo job end to end (separate processes, real outputs)."""

from __future__ import annotations

from pathlib import Path

import cv2

from pickbus.testing.match_runner import MatchRunner


def test_scripted_demo_picks_a_block_and_writes_pngs(tmp_path: Path) -> None:
    r = MatchRunner(timeout_s=600.0).run(["demo", "--scripted", "--out", str(tmp_path)])
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    result = r.json()
    assert result["ok"] and result["held"] and result["block"] in result["on_goal_platform"]
    for name in ("camera.png", "overview.png"):
        img = cv2.imread(str(tmp_path / name))
        assert img is not None and img.std() > 5, f"{name} missing or blank"
    assert (tmp_path / "camera.png").exists()
    camera = cv2.imread(str(tmp_path / "camera.png"))
    assert camera is not None and camera.shape == (448, 800, 3)
