"""What a recording holds: :func:`summarize` reads an MCAP file into a JSON-ready dict,
:func:`format_text` renders it for ``pickbus inspect`` (the verb: :mod:`services.recorder.inspect`).

Input: a path to an MCAP file (indexed or not). Output: the summary dict (duration, size,
compression, channels, sequence gaps, metadata) or its text.

Duration, size, compression; per channel: topic, schema, message count, first/last log time and
rate; sequence gaps per channel (from the ``sequence_gaps`` metadata the recorder writes at close,
or, with ``--scan`` or when that record is missing, recomputed from the messages' sequence
numbers); every metadata record. Counts and times come from the summary and the message indexes,
so an indexed file is summarised without decompressing it. A file without a summary (a crashed
recording) is scanned record by record and reported as ``indexed: false``.
"""

from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message, Metadata, Schema

from pickbus.mcap.channels import is_derived
from pickbus.mcap.recover import ScanReport, scan
from pickbus.mcap.seq_stats import SeqStats

__all__ = ["summarize", "format_text"]


def _index_times(f: Any, summary: Any) -> dict[int, tuple[int, int]]:
    """(first, last) log time per channel from the message index records (no decompression)."""
    out: dict[int, tuple[int, int]] = {}
    for ci in summary.chunk_indexes:
        for cid, off in ci.message_index_offsets.items():
            f.seek(off)
            head = f.read(9 + 6)
            if len(head) < 15 or head[0] != 0x07:
                continue
            n = struct.unpack_from("<I", head, 11)[0] // 16
            if n == 0:
                continue
            body = f.read(16 * n)
            times = struct.unpack_from(f"<{2 * n}Q", body)[0::2]
            lo, hi = min(times), max(times)
            if cid in out:
                a, b = out[cid]
                out[cid] = (min(a, lo), max(b, hi))
            else:
                out[cid] = (lo, hi)
    return out


def _scan_channels(path: Path, seq_only: bool) -> tuple[dict[int, dict[str, Any]], dict[str, dict[str, str]], ScanReport]:
    """Channels (with counts, times, sequence stats) and metadata from a full scan."""
    chans: dict[int, dict[str, Any]] = {}
    schemas: dict[int, str] = {}
    meta: dict[str, dict[str, str]] = {}
    seq: dict[int, SeqStats] = {}
    rep = ScanReport()
    with open(path, "rb") as f:
        for r in scan(f, rep):
            if isinstance(r, Schema):
                schemas[r.id] = r.name
            elif isinstance(r, Channel):
                chans.setdefault(r.id, {"id": r.id, "topic": r.topic, "schema": schemas.get(r.schema_id, ""),
                                        "message_encoding": r.message_encoding, "metadata": dict(r.metadata),
                                        "count": 0, "first_ns": None, "last_ns": None})
            elif isinstance(r, Message):
                c = chans.get(r.channel_id)
                if c is None:
                    continue
                c["count"] += 1
                c["first_ns"] = r.log_time if c["first_ns"] is None else min(c["first_ns"], r.log_time)
                c["last_ns"] = r.log_time if c["last_ns"] is None else max(c["last_ns"], r.log_time)
                if not is_derived(c["metadata"]):
                    st = seq.get(r.channel_id)
                    if st is None:
                        st = seq[r.channel_id] = SeqStats()
                    st.update(r.sequence)
            elif isinstance(r, Metadata):
                meta[r.name] = dict(r.metadata)
    for cid, st in seq.items():
        if st.first_seq:
            chans[cid]["seq"] = st.as_dict()
    return chans, meta, rep


def summarize(path: str | Path, scan_messages: bool = False) -> dict[str, Any]:
    """Everything ``pickbus inspect`` reports, as a JSON-ready dict."""
    path = Path(path)
    out: dict[str, Any] = {"path": str(path), "size_bytes": path.stat().st_size}
    chans: dict[int, dict[str, Any]] = {}
    meta: dict[str, dict[str, str]] = {}
    summary = None
    with open(path, "rb") as f:
        try:
            reader = make_reader(f)
            header = reader.get_header()
            out["library"] = header.library
            out["profile"] = header.profile
            summary = reader.get_summary()
        except (McapError, Exception):
            summary = None
        if summary is not None and summary.statistics is not None:
            st = summary.statistics
            out["indexed"] = True
            out["message_count"] = st.message_count
            out["chunk_count"] = st.chunk_count
            out["start_ns"], out["end_ns"] = st.message_start_time, st.message_end_time
            out["compression"] = sorted({ci.compression or "none" for ci in summary.chunk_indexes})
            out["compressed_bytes"] = sum(ci.compressed_size for ci in summary.chunk_indexes)
            out["uncompressed_bytes"] = sum(ci.uncompressed_size for ci in summary.chunk_indexes)
            times = _index_times(f, summary)
            for cid, ch in sorted(summary.channels.items()):
                first, last = times.get(cid, (None, None))
                chans[cid] = {"id": cid, "topic": ch.topic,
                              "schema": summary.schemas[ch.schema_id].name if ch.schema_id in summary.schemas else "",
                              "message_encoding": ch.message_encoding, "metadata": dict(ch.metadata),
                              "count": st.channel_message_counts.get(cid, 0), "first_ns": first, "last_ns": last}
            meta = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
    if summary is None or summary.statistics is None or scan_messages or "sequence_gaps" not in meta:
        scanned, smeta, rep = _scan_channels(path, seq_only=summary is not None)
        if summary is None or summary.statistics is None:
            out["indexed"] = False
            out["truncated_bytes"] = rep.truncated_bytes
            out["chunks_ok"], out["chunks_bad"] = rep.chunks_ok, rep.chunks_bad
            chans, meta = scanned, smeta
            firsts = [c["first_ns"] for c in chans.values() if c["first_ns"] is not None]
            lasts = [c["last_ns"] for c in chans.values() if c["last_ns"] is not None]
            out["message_count"] = sum(c["count"] for c in chans.values())
            out["start_ns"], out["end_ns"] = (min(firsts), max(lasts)) if firsts else (0, 0)
            out["compression"] = [rep.compression or "none"]
        else:
            for cid, c in scanned.items():
                if "seq" in c and cid in chans:
                    chans[cid]["seq"] = c["seq"]
        out["gaps_source"] = "scan"
    else:
        out["gaps_source"] = "metadata"
        gaps = meta.get("sequence_gaps", {})
        for c in chans.values():
            g = gaps.get(c["topic"])
            if g:
                try:
                    c["seq"] = json.loads(g)
                except ValueError:
                    pass
    dur = max(0, out.get("end_ns", 0) - out.get("start_ns", 0)) / 1e9
    out["duration_s"] = dur
    total_gaps = total_missing = 0
    for c in chans.values():
        span = ((c["last_ns"] or 0) - (c["first_ns"] or 0)) / 1e9
        c["rate_hz"] = (c["count"] - 1) / span if c["count"] > 1 and span > 0 else 0.0
        c["derived"] = is_derived(c["metadata"])
        s = c.get("seq")
        if s:
            total_gaps += int(s.get("gaps", 0))
            total_missing += int(s.get("missing", 0))
    out["sequence_gaps"] = total_gaps
    out["sequence_missing"] = total_missing
    out["channels"] = [chans[k] for k in sorted(chans)]
    out["metadata"] = meta
    rs = meta.get("recorder_stats", {})
    if rs:
        out["recorder_dropped"] = int(rs.get("dropped", "0") or 0)
    return out


def format_text(d: dict[str, Any], full_metadata: bool = False) -> str:
    """Human-readable summary."""
    lines = [f"file:        {d['path']}",
             f"size:        {d['size_bytes'] / 1e6:.1f} MB" + (
                 f" ({d['uncompressed_bytes'] / 1e6:.1f} MB uncompressed)" if d.get("uncompressed_bytes") else ""),
             f"indexed:     {'yes' if d.get('indexed') else 'NO (run pickbus mcap recover)'}"
             + (f", {d.get('truncated_bytes', 0)} bytes of incomplete tail" if not d.get("indexed") else ""),
             f"duration:    {d['duration_s']:.3f} s  ({d.get('start_ns', 0)} .. {d.get('end_ns', 0)} ns log time)",
             f"messages:    {d.get('message_count', 0)} in {d.get('chunk_count', '?')} chunks, "
             f"compression {','.join(d.get('compression', []))}",
             f"seq gaps:    {d['sequence_gaps']} gaps, {d['sequence_missing']} missing (from {d['gaps_source']})"]
    if "recorder_dropped" in d:
        lines.append(f"dropped:     {d['recorder_dropped']} (by the recorder)")
    lines.append("")
    w = max([len(c["topic"]) for c in d["channels"]] + [5])
    lines.append(f"{'topic'.ljust(w)}  {'count':>8}  {'rate Hz':>8}  {'gaps':>5}  schema")
    for c in d["channels"]:
        s = c.get("seq") or {}
        gaps = str(s.get("gaps", "")) if s else "-"
        lines.append(f"{c['topic'].ljust(w)}  {c['count']:>8}  {c['rate_hz']:>8.2f}  {gaps:>5}  {c['schema'] or '(none)'}")
    lines.append("")
    for name, m in d["metadata"].items():
        lines.append(f"metadata {name}:")
        for k, v in m.items():
            if name == "sequence_gaps" and not full_metadata and not k.startswith("_"):
                continue
            v = str(v)
            if not full_metadata and len(v) > 100:
                v = v[:97].replace("\n", " ") + "..."
            lines.append(f"  {k}: {v}")
    return "\n".join(lines)
