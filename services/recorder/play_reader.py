"""The player's read-ahead: a child process decompresses and parses the MCAP file (which holds the
GIL for milliseconds at a time) and streams framed messages to the player, which queues them.

Input: the file, the window of log time and the channel ids. Output: ``(channel id, log time,
data)`` in log-time order in the player's queue (the messages themselves:
:func:`pickbus.mcap.reader.window`).

Frames on the child's stdout: ``<channel id u16><log time u64><length u32>`` then the payload.
"""

from __future__ import annotations

import collections
import struct
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

from mcap.reader import make_reader

from pickbus.log import kv
from pickbus.mcap.reader import window

__all__ = ["reader_child", "read_ahead", "QUEUE_BYTES", "QUEUE_ITEMS"]

_FRAME = struct.Struct("<HQI")  # reader child -> player: channel id, log time, payload length
QUEUE_BYTES = 256 * 1024 * 1024  #: most payload bytes queued ahead of the publishing thread
QUEUE_ITEMS = 20000              #: most messages queued ahead


def reader_child(argv: list[str]) -> int:
    """The reader process: ``FILE LO HI CIDS`` -> framed (channel id, log time, data) on stdout, in
    log-time order, for the channels ``CIDS`` (comma-separated) with ``LO <= log time <= HI``."""
    path, lo, hi, cids_text = argv[0], int(argv[1]), int(argv[2]), argv[3]
    cids = {int(c) for c in cids_text.split(",") if c}
    out = sys.stdout.buffer
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                return 2
            for cid, t, data in window(reader, summary, lo, hi, cids):
                out.write(_FRAME.pack(cid, t, len(data)))
                out.write(data)
        out.flush()
    except (BrokenPipeError, KeyboardInterrupt):
        return 0
    return 0


def read_ahead(file: Path, lo: int, hi: int, cids: list[int], q: collections.deque[tuple[int, int, bytes] | None],
               cond: threading.Condition, budget: list[int], stop: threading.Event, log: Any) -> None:
    """Feed ``q`` with ``(channel id, log time, data)`` of channels ``cids`` in ``[lo, hi]`` from a
    reader child, keeping at most :data:`QUEUE_BYTES` (``budget[0]``) and :data:`QUEUE_ITEMS`
    queued; ``None`` marks the end. Returns when the file is done or ``stop`` is set."""
    argv = [sys.executable, "-c", "import sys; from services.recorder.play_reader import reader_child; "
            "sys.exit(reader_child(sys.argv[1:]))", str(file), str(lo), str(hi), ",".join(str(c) for c in sorted(cids))]
    proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
    if proc.stdout is None:  # (cannot happen with stdout=PIPE)
        raise RuntimeError("reader child has no stdout")
    f = proc.stdout
    hdr = _FRAME.size
    try:
        while not stop.is_set():
            head = f.read(hdr)
            if len(head) < hdr:
                break
            cid, t, n = _FRAME.unpack(head)
            data = f.read(n) if n else b""
            if len(data) < n:
                break
            with cond:
                while (budget[0] > QUEUE_BYTES or len(q) > QUEUE_ITEMS) and not stop.is_set():
                    cond.wait(0.1)
                if stop.is_set():
                    return
                q.append((cid, t, data))
                budget[0] += n
                cond.notify_all()
    finally:
        with cond:
            q.append(None)
            cond.notify_all()
        if proc.poll() is None:
            proc.terminate()
        try:
            f.close()
        except OSError:
            pass
        try:
            proc.wait(5.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        if proc.returncode not in (0, -15, None) and not stop.is_set():
            log.warning("reader process failed", extra=kv(rc=proc.returncode))
