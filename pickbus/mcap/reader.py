"""An indexed MCAP recording opened for replay (:class:`Recording`), and the messages of a window
of log time in log-time order (:func:`window`), for ``pickbus play`` and its read-ahead process.

Input: the path of an indexed file (one without a summary, a crashed recording, is refused with a
pointer to ``pickbus mcap recover``). Outputs: its summary, metadata records, recorded cell,
message counts, the Zenoh encoding of each channel, and ``(channel id, log time, data)`` of the
messages of chosen channels between two log times.
"""

from __future__ import annotations

from pathlib import Path
from typing import IO, Any, Iterable, Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel

from pickbus.bus import keys
from pickbus.mcap.channels import zenoh_encoding

__all__ = ["Recording", "window"]


def window(reader: Any, summary: Any, lo: int, hi: int, cids: Iterable[int]) -> Iterator[tuple[int, int, bytes]]:
    """``(channel id, log time, data)`` of the channels ``cids`` with ``lo <= log time <= hi``, in
    log-time order (``reader``, ``summary``: the ``mcap`` library's reader of the file and its summary)."""
    wanted = set(cids)
    topics = sorted({summary.channels[c].topic for c in wanted if c in summary.channels})
    if not topics:
        return
    for _schema, ch, m in reader.iter_messages(topics=topics, starting_at=lo, ending_at=hi, log_time_order=True):
        if ch.id in wanted:
            yield ch.id, m.log_time, m.data


class Recording:
    """An indexed MCAP file open for reading; ValueError if it is not one (see the module docstring)."""

    def __init__(self, path: str | Path) -> None:
        self.path = path
        self._f: IO[bytes] = open(path, "rb")
        try:
            self.reader = make_reader(self._f)
            summary = self.reader.get_summary()
        except (McapError, Exception) as exc:
            self._f.close()
            raise ValueError(f"{path}: not a readable, indexed MCAP file ({exc or type(exc).__name__}); if the "
                             f"recording was cut off, run `pickbus mcap recover {path} FIXED.mcap`") from None
        if summary is None or summary.statistics is None:
            self._f.close()
            raise ValueError(f"{path} has no summary; run `pickbus mcap recover {path} FIXED.mcap`")
        self.summary = summary
        self.statistics = summary.statistics
        self.metadata = {m.name: dict(m.metadata) for m in self.reader.iter_metadata()}

    @property
    def channels(self) -> dict[int, Channel]:
        return dict(self.summary.channels)

    def recorded_cell(self) -> str:
        """The cell the recording was made in: its ``pickbus`` metadata, else the first bus key's."""
        cell = self.metadata.get("pickbus", {}).get("cell")
        if cell:
            return cell
        for ch in self.summary.channels.values():
            p = keys.split_key(ch.topic)
            if p is not None:
                return p.cell
        return ""

    def count(self, cid: int) -> int:
        """Messages on channel ``cid``."""
        return int(self.statistics.channel_message_counts.get(cid, 0))

    def encoding(self, ch: Channel) -> str:
        """The Zenoh encoding to publish channel ``ch`` with."""
        return zenoh_encoding(ch, self.summary.schemas)

    def messages(self, lo: int, hi: int, cids: Iterable[int]) -> Iterator[tuple[int, int, bytes]]:
        """:func:`window` of this file."""
        return window(self.reader, self.summary, lo, hi, cids)

    def close(self) -> None:
        self._f.close()
