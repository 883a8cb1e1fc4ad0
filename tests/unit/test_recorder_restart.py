"""A recorder given a folder writes a new file per start
(:func:`services.recorder.service.output_path`): a new timestamped name per start, a
numbered one when that name is taken, a file name kept as it is. Two real starts into one folder:
tests/bus/test_recorder_restart.py."""

from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

from services.recorder.service import output_path


def test_a_folder_gets_a_new_name_per_start_and_a_file_name_is_kept(tmp_path: Path) -> None:
    now = datetime(2026, 1, 2, 3, 4, 5, tzinfo=timezone.utc)
    first = output_path(str(tmp_path), "cellA", now)
    assert first == tmp_path / "cellA-20260102T030405Z.mcap"
    first.write_bytes(b"x")
    assert output_path(str(tmp_path), "cellA", now) == tmp_path / "cellA-20260102T030405Z-1.mcap"
    assert output_path(str(tmp_path / "new") + "/", "cellA", now) == tmp_path / "new" / "cellA-20260102T030405Z.mcap"
    assert output_path(str(tmp_path / "run.mcap"), "cellA", now) == tmp_path / "run.mcap"
