"""Sequence-number bookkeeping per channel (from ``header.seq``): gaps, duplicates, restarts."""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SeqStats"]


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
