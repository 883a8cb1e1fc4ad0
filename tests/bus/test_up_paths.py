"""compose.yaml's container paths have a host meaning for the local launcher, for real.

A real `pickbus up --only recorder` (router and recorder) in a temporary working directory records
into that directory's ``runs/`` a file the mcap reader decodes, and writes nothing to the host's
``/runs``. The meaning itself (the recorder's ``/runs/`` under `pickbus up` is ``./runs`` of its
working directory, or ``$PICKBUS_RUNS``; the secrets and config folders likewise), no process:
tests/unit/test_up_paths.py.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.v1 import match_pb2

CLI = [sys.executable, "-m", "pickbus.cli.main"]
ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------- a real `pickbus up`

def _decode(path: Path) -> dict[str, list[match_pb2.MatchScore]]:
    """Topic -> its MatchScore messages; every message is decoded with the file's own descriptors."""
    out: dict[str, list[match_pb2.MatchScore]] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, f"{path}: not finished (no summary)"
        for schema, channel, message in reader.iter_messages():
            assert schema is not None and schema.encoding == "protobuf", channel.topic
            pool = descriptor_pool.DescriptorPool()
            for fd in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
                pool.Add(fd)
            cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
            msg = cls.FromString(message.data)
            rows = out.setdefault(channel.topic, [])
            if schema.name == "pickbus.v1.MatchScore":
                rows.append(match_pb2.MatchScore.FromString(msg.SerializeToString()))
    return out


def _runs_files() -> set[str]:
    try:
        return set(os.listdir("/runs"))
    except OSError:
        return set()


def test_up_records_under_its_working_directory_and_not_in_slash_runs(tmp_path: Path) -> None:
    cell = f"paths{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    before = _runs_files()
    env = {k: v for k, v in os.environ.items() if k not in ("PICKBUS_RUNS", "PICKBUS_SECRETS", "PICKBUS_IDENTITY",
                                                           "PICKBUS_RECORD_OUTPUT", "COMPOSE_PROFILES")}
    env.update({"PICKBUS_CELL": cell, "PICKBUS_RECORD_TIME": "wall",   # no sim here: no bus clock to wait for
                "PICKBUS_COMPOSE": str(ROOT / "compose.yaml"),   # the checkout's (the work folder has none)
                "PYTHONPATH": os.pathsep.join([str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])})
    log = tmp_path / "up.log"
    work = tmp_path / "work"
    work.mkdir()
    with open(log, "wb") as out:
        up = subprocess.Popen([*CLI, "up", "--router", endpoint, "--only", "recorder", "--no-color"],
                              cwd=work, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        with Node("paths-test", BusConfig(cell=cell, connect=(endpoint,)), clock=False) as node:
            end = time.monotonic() + 180.0
            while "recorder" not in node.live_services():
                assert up.poll() is None, log.read_text(errors="replace")[-3000:]
                assert time.monotonic() < end, log.read_text(errors="replace")[-3000:]
                time.sleep(0.5)
            time.sleep(1.0)   # its subscriber declared through the router
            score = node.publisher(keys.SCORE, match_pb2.MatchScore)
            time.sleep(0.3)
            for t in (1.0, 2.0, 3.0):
                score.put(match_pb2.MatchScore(match_time_s=t, duration_s=3.0, final=t == 3.0))
            time.sleep(1.5)
    finally:
        if up.poll() is None:
            up.send_signal(signal.SIGTERM)
        try:
            code = up.wait(90)
        except subprocess.TimeoutExpired:
            up.kill()
            code = up.wait()
    text = log.read_text(errors="replace")
    assert code == 0, text[-3000:]
    assert "recorder stopped (exit code 0)" in text, text[-3000:]   # SIGTERM: a clean stop, the file finished
    files = sorted((work / "runs").glob(f"{cell}-*.mcap"))
    assert len(files) == 1, (sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")), text[-3000:])
    topics = _decode(files[0])
    scores = topics.get(keys.SCORE.expr(cell), [])
    assert [s.match_time_s for s in scores] == [1.0, 2.0, 3.0] and scores[-1].final, topics.keys()
    assert keys.SERVICE_STATUS.expr(cell, service="recorder") in topics   # its own status, recorded too
    assert not any(work.glob("secrets")), "nothing made a secrets folder: the plain profile has none"
    assert _runs_files() == before, f"written to /runs: {_runs_files() - before}"
