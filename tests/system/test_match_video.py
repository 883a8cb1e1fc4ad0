"""`pickbus match --video`: the overview MP4 is drawn from the bus by the match process (bridge.sim.scene),
not rendered by the sim, and shows the match: every frame of the match's sim time, the arm moving."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from pickbus.testing.match_runner import run_match


def test_a_match_video_is_drawn_from_the_bus_and_shows_the_arm_moving(tmp_path: Path) -> None:
    video = tmp_path / "match.mp4"
    out = run_match(["--seed", "0", "--duration", "12", "--strategy", "static", "--video", str(video),
                     "--video-fps", "5", "--logs", str(tmp_path / "logs")])
    assert out["_rc"] == 0 and out["video"] == str(video.resolve()), out["_stderr"]
    cap = cv2.VideoCapture(str(video))
    frames = []
    ok, f = cap.read()
    while ok:
        frames.append(f)
        ok, f = cap.read()
    cap.release()
    assert len(frames) >= 12 * 5, len(frames)          # a frame each 0.2 s of the match's sim time
    assert frames[0].shape == (720, 1280, 3) and frames[0].std() > 5
    moved = float(np.abs(frames[0].astype(np.int16) - frames[-1].astype(np.int16)).mean())
    assert moved > 0.5, moved                            # the arm (and the turntable) moved between them
