"""A service re-run against a recorded lockstep match, the player its lockstep coordinator.

A 10 s static match is played and recorded (``pickbus match --record``, lockstep time: the file
holds the match's own lockstep protocol, and statuses stamped in wall time before sim time
started). A fresh perception runs on lockstep time as the only participant, and ``pickbus play
--lockstep perception-blue --replace perception`` replays the recording into its cell: the recorded
protocol is not replayed (the player coordinates now: replayed, the recorded strategy's markers
made it a member, dropped again and again after the grace), and the live perception answers every
recorded image with the detections perception gave in the match (lockstep on both sides: the same
image and joint state, the same code). How a message's tick is chosen: tests/unit/test_play_lockstep.py.
"""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from pickbus.bus import keys
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from pickbus.testing.match_runner import MatchRunner, run_match
from pickbus.testing.procs import proc_env, start_proc
from pickbus.v1 import perception_pb2

CLI = [sys.executable, "-m", "pickbus.cli.main"]


def _detections(path: Path) -> dict[int, list[str]]:
    """image_seq -> detected block ids, as recorded."""
    out: dict[int, list[str]] = {}
    with open(path, "rb") as fh:
        for _s, ch, _m, d in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            if ch.topic.startswith("pickbus/") and ch.topic.endswith("/perception/blue/detections"):
                out[d.image_seq] = sorted(b.block_id for b in d.detections)
    return out


def test_perception_re_run_on_a_recorded_lockstep_match_answers_every_frame(bus: BusConfig, tmp_path: Path) -> None:
    rec = tmp_path / "match.mcap"
    run_match(["--seed", "0", "--strategy", "static", "--duration", "10", "--record", str(rec),
               "--logs", str(tmp_path / "logs")])
    recorded = _detections(rec)
    assert len(recorded) >= 4, f"the match recorded {len(recorded)} detections only"
    env = {**proc_env(bus), "PICKBUS_CLOCK": "lockstep", "PICKBUS_LOCKSTEP_PARTICIPANTS": "perception-blue"}
    perc = start_proc("perception-rerun", [*CLI, "perception", "--arm", "blue"], env)
    live: dict[int, list[str]] = {}
    got = threading.Condition()

    def on_detections(d: perception_pb2.BlockDetections) -> None:
        with got:
            live[d.image_seq] = sorted(b.block_id for b in d.detections)
            got.notify_all()

    try:
        with Node("rx", bus, clock=False) as node:
            node.subscribe(keys.DETECTIONS, perception_pb2.BlockDetections, on_detections, arm="blue")
            p = MatchRunner(proc_env(bus), timeout_s=120.0).run(
                ["play", str(rec), "--cell", bus.cell, "--replace", "perception", "--lockstep", "perception-blue",
                 "--no-progress", "--json"])
            assert p.returncode == 0, p.stderr[-3000:]
            summary = p.result or json.loads(p.stdout.strip().splitlines()[-1])
            # perception published the last detections before its last Done marker: on their way here
            with got:
                got.wait_for(lambda: len(live) >= len(recorded), timeout=10.0)
    finally:
        assert perc.stop() == 0, perc.log()[-3000:]
    barrier = summary["lockstep"]
    assert not barrier["dropped"], barrier
    assert barrier["releases"] < 200, f"bus time ran on without the recording: {barrier}"
    assert live == recorded, (f"live {len(live)} vs recorded {len(recorded)} frames; "
                              f"first differences {[k for k in recorded if live.get(k) != recorded[k]][:5]}")
