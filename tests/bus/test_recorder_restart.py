"""A recorder given a folder writes a new file per start, so a restart policy (compose's
``restart: on-failure``) never meets its own earlier output: a real `pickbus record` started twice
behind a real router leaves two complete MCAP files. (The names a folder gets, no process:
tests/unit/test_recorder_restart.py.)"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from mcap.reader import make_reader

from pickbus.bus.config import BusConfig
from pickbus.testing.procs import proc_env

CLI = [sys.executable, "-m", "pickbus.cli.main"]


def test_two_starts_into_one_folder_leave_two_recordings(router: str, cell: str, tmp_path: Path) -> None:
    env = proc_env(BusConfig(cell=cell, connect=(router,)))
    out = tmp_path / "runs"
    for _ in range(2):
        r = subprocess.run([*CLI, "record", "-o", f"{out}/", "--duration", "1", "--time-source", "wall"],
                           env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
    files = sorted(out.glob(f"{cell}-*.mcap"))
    assert len(files) == 2, files
    for f in files:
        with open(f, "rb") as fh:
            assert make_reader(fh).get_summary() is not None, f  # finished: summary and index written
