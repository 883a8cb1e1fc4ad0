"""``pickbus bench report``: a result file's figures, its runs as a table and its nested objects as
sections, rendered from the file with no per-bench code."""

from __future__ import annotations

import json
from pathlib import Path

from pickbus.cli.bench_report import MAX_ROWS, report


def test_a_result_file_becomes_tables(tmp_path: Path) -> None:
    runs = [{"seed": s, "score": 1000.0 + s, "teams": {"blue": {}}} for s in range(MAX_ROWS + 3)]
    (tmp_path / "match.json").write_text(json.dumps({
        "identical_on_rerun": True, "wall_s": 1581.25, "seeds": [1, 2, 3], "runs": runs,
        "standings": {"first": {"entry": "predictive", "points": 22}}}))
    (tmp_path / "broken.json").write_text("{not json")
    text = report(tmp_path)
    assert "## broken" in text and "not readable as JSON" in text
    assert "| `identical_on_rerun` | true |" in text and "| `wall_s` | 1581 |" in text
    assert "| `seeds` | 1, 2, 3 |" in text
    assert "### match / runs" in text and "| `seed` | `score` |" in text   # a column per scalar field
    assert "| 0 | 1000 |" in text and "(3 more rows in the file)" in text
    assert "#### match / standings / first" in text and "| `points` | 22 |" in text
