"""Verify an MCAP file end to end (``pickbus mcap check``): every record and chunk CRC by a scan,
then the summary, the indexes and the schemas through the ``mcap`` library's reader.

Input: a path. Output: a :class:`CheckReport` (records and messages read, complete chunks, and the
problems found; none means the file is a valid, indexed recording).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from mcap.reader import make_reader

from pickbus.mcap.recover import ScanReport, scan

__all__ = ["CheckReport", "check"]


@dataclass
class CheckReport:
    """What :func:`check` found."""

    records: int = 0
    scan: ScanReport = field(default_factory=ScanReport)
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def check(path: str | Path) -> CheckReport:
    """Read ``path`` end to end: truncation, corrupt chunks, a missing summary, message counts that
    disagree with it, channels without a schema, each as one line of ``problems``."""
    out = CheckReport()
    rep, problems = out.scan, out.problems
    try:
        with open(path, "rb") as f:
            out.records = sum(1 for _ in scan(f, rep))
            f.seek(0)
            try:
                reader = make_reader(f, validate_crcs=True)
                summary = reader.get_summary()
                if summary is None or summary.statistics is None:
                    problems.append("no summary")
                else:
                    counted = sum(1 for _ in reader.iter_messages(log_time_order=False))
                    if counted != summary.statistics.message_count:
                        problems.append(f"summary says {summary.statistics.message_count} messages, read {counted}")
                    for cid, ch in summary.channels.items():
                        if ch.schema_id == 0:
                            problems.append(f"channel {ch.topic} has no schema")
            except Exception as exc:
                problems.append(f"summary/index: {exc}")
    except (OSError, ValueError) as exc:
        problems.append(str(exc))
        out.records = 0
    if rep.truncated:
        problems.append(f"truncated: {rep.truncated_bytes} bytes of incomplete tail")
    if rep.chunks_bad:
        problems.append(f"{rep.chunks_bad} corrupt chunks")
    problems += rep.errors
    return out
