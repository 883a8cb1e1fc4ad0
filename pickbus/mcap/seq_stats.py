"""Sequence-number bookkeeping per channel (from ``header.seq``): gaps, duplicates, restarts, and
the ``sequence_gaps`` metadata record that carries them in a file.

Input: the sequence numbers of one channel's messages, in order (:meth:`SeqStats.update`).
Output: the counters (:meth:`SeqStats.as_dict`) and, over channels, the ``sequence_gaps`` record
(:func:`gaps_record`: one JSON object per topic plus ``_total_gaps`` and ``_total_missing``),
written by the recorder at close and by ``pickbus mcap recover``, read by ``pickbus inspect``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Iterable

__all__ = ["SeqStats", "gaps_record"]


@dataclass
class SeqStats:
    """Sequence-number bookkeeping of one channel (from ``header.seq``)."""

    count: int = 0
    first_seq: int = 0
    last_seq: int = 0
    gaps: int = 0           # times the sequence jumped forward by more than one
    missing: int = 0        # messages implied missing by those jumps
    duplicates: int = 0     # seq equal to the previous one (e.g. a latched re-publication)
    out_of_order: int = 0   # seq lower than the previous one (not a restart)
    restarts: int = 0       # seq back to 1 (publisher restarted)

    def update(self, seq: int) -> None:
        self.count += 1
        if seq <= 0:
            return
        if self.first_seq == 0:
            self.first_seq = self.last_seq = seq
            return
        last = self.last_seq
        if seq == last + 1:
            pass
        elif seq > last + 1:
            self.gaps += 1
            self.missing += seq - last - 1
        elif seq == last:
            self.duplicates += 1
        elif seq == 1:
            self.restarts += 1
        else:
            self.out_of_order += 1
        if seq > last or seq == 1:
            self.last_seq = seq

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


def gaps_record(entries: Iterable[tuple[str, SeqStats]]) -> dict[str, str]:
    """The ``sequence_gaps`` metadata of ``(topic, stats)`` pairs, in their order: each topic's
    stats as JSON, then ``_total_gaps`` and ``_total_missing`` over all of them."""
    out: dict[str, str] = {}
    total_gaps = total_missing = 0
    for topic, st in entries:
        out[topic] = json.dumps(st.as_dict(), sort_keys=True)
        total_gaps += st.gaps
        total_missing += st.missing
    out["_total_gaps"] = str(total_gaps)
    out["_total_missing"] = str(total_missing)
    return out
