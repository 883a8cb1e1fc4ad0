"""The MCAP library (:mod:`pickbus.mcap`) without a bus: a file written by the writer reads back
through the replay reader, passes the check, and a cut-off copy fails it and is recovered with the
``sequence_gaps`` record the recorder would have written; channel metadata as the recorder writes
it and the player reads it. The recorder and the player on a real bus: tests/bus/test_recorder.py,
tests/bus/test_player.py."""

from __future__ import annotations

import json
from pathlib import Path

from pickbus.bus.wire import encoding_string
from pickbus.mcap.channels import channel_metadata, is_derived, is_latched, message_encoding, zenoh_encoding
from pickbus.mcap.check import check
from pickbus.mcap.inspect import summarize
from pickbus.mcap.reader import Recording
from pickbus.mcap.recover import recover
from pickbus.mcap.seq_stats import SeqStats, gaps_record
from pickbus.mcap.writer import McapWriter
from pickbus.v1 import robot_pb2

KEY = "pickbus/c1/robot/blue/joint_state"
ENC = encoding_string("pickbus.v1.JointState")


def _write(path: Path, n: int = 200) -> None:
    with McapWriter(path, chunk_size=2000) as w:
        sid = w.schema_for("pickbus.v1.JointState")
        cid = w.register_channel(KEY, message_encoding("application/protobuf", sid), sid,
                                 channel_metadata(KEY, ENC, False, ("pickbus/*/robot/**",)))
        for i in range(1, n + 1):
            m = robot_pb2.JointState()
            m.header.seq = i
            w.add_message(cid, i * 1_000_000, i * 1000, i if i < 50 or i > 60 else 0, m.SerializeToString())
        w.add_metadata("pickbus", {"cell": "c1"})


def test_channel_metadata_round_trip(tmp_path: Path) -> None:
    meta = channel_metadata(KEY, ENC, False, ("pickbus/*/robot/**",))
    assert meta == {"zenoh_encoding": ENC, "derived": "false", "service": "robot", "latched": "true"}
    assert is_latched(meta) and not is_derived(meta)
    assert channel_metadata("foxglove/tf", "x", True, ()) == {"zenoh_encoding": "x", "derived": "true"}
    assert message_encoding("application/json", 0) == "application/json"
    path = tmp_path / "a.mcap"
    _write(path)
    rec = Recording(path)
    try:
        (cid, ch), = rec.channels.items()
        assert zenoh_encoding(ch, rec.summary.schemas) == ENC == rec.encoding(ch)
        assert rec.recorded_cell() == "c1" and rec.count(cid) == 200
        got = list(rec.messages(10_000_000, 20_000_000, {cid}))
        assert [t for _c, t, _d in got] == [i * 1_000_000 for i in range(10, 21)]
    finally:
        rec.close()


def test_check_recover_and_gaps(tmp_path: Path) -> None:
    path, cut, fixed = tmp_path / "a.mcap", tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    _write(path)
    assert check(path).ok
    data = path.read_bytes()
    cut.write_bytes(data[:len(data) // 2])
    rep = check(cut)
    assert not rep.ok and rep.scan.truncated
    scan, counts = recover(cut, fixed)
    assert check(fixed).ok and counts[KEY] == scan.messages > 0
    gaps = summarize(fixed)["metadata"]["sequence_gaps"]
    assert gaps["_computed_by"] == "pickbus mcap recover"
    st = SeqStats()
    for i in range(1, 5):
        st.update(i if i != 2 else 3)
    record = gaps_record([("k", st)])
    assert record == {"k": json.dumps(st.as_dict(), sort_keys=True), "_total_gaps": "1", "_total_missing": "1"}
