"""The MCAP recorder as a real `pickbus record` process behind a real router: complete decoding from
the file's own descriptors, counts, metadata, sequence gaps, sim-clock log times, SIGKILL + recover,
refusal to overwrite, unwritable paths, a full disk, rotation. The writer's errors, the header scan,
sequence stats, the receive clock and the Foxglove converters, no process: tests/unit/test_recorder.py."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from unittest import mock
from typing import Any

import pytest
import zenoh

import pickbus
from pickbus.bus import keys
from pickbus.bus.codec import encoding_for
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Node
from services.recorder.recv_clock import RecvClock
from pickbus.testing.match_runner import last_json
from pickbus.testing.procs import Proc, proc_env, start_proc
from pickbus.testing.traffic import SimTraffic
from pickbus.v1 import common_pb2, match_pb2, perception_pb2, robot_pb2
from pickbus.world.config import default_world_path

CLI = [sys.executable, "-m", "pickbus.cli.main"]
WORLD = default_world_path()


def _wait_log(proc: Proc, needle: str, timeout_s: float = 20.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if needle in proc.log():
            return
        if not proc.alive():
            raise AssertionError(f"{proc.name} exited ({proc.popen.returncode}):\n{proc.log()[-3000:]}")
        time.sleep(0.05)
    raise AssertionError(f"{proc.name}: no {needle!r} within {timeout_s} s:\n{proc.log()[-3000:]}")


def start_recorder(bus: BusConfig, out: Path, *extra: str, env: dict[str, str] | None = None,
                   prefix: list[str] | None = None) -> Proc:
    """`pickbus record` as a process; returns once it records (subscriber declared)."""
    proc = start_proc("record", [*(prefix or []), *CLI, "record", "-o", str(out), *extra], env or proc_env(bus))
    _wait_log(proc, '"msg": "recording"')
    time.sleep(0.4)  # let the subscriber declaration reach the publishers through the router
    return proc


def run_cli(*argv: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*CLI, *argv], capture_output=True, text=True, timeout=timeout)


def _wait_matched(t: SimTraffic, timeout_s: float = 20.0) -> None:
    """Until every stream's publisher knows of a subscriber (the recorder's, through the router):
    a put before that is dropped at the publisher, and the test counts every message."""
    deadline = time.monotonic() + timeout_s
    while not all(p.has_subscribers() for p in t.pubs.values()):
        if time.monotonic() > deadline:
            raise TimeoutError(f"no subscriber for {[k for k, p in t.pubs.items() if not p.has_subscribers()]}")
        time.sleep(0.01)


def _traffic(bus: BusConfig, seconds: float, **kw: Any) -> dict[str, int]:
    """Publish :class:`SimTraffic` for ``seconds``; the counts published per key. The traffic classes
    are off for its publishers (``PICKBUS_QOS=off``): in realtime a bulk sample (a camera image) is
    dropped by design when the way to the router is congested (pickbus.bus.endpoints.DROP_CLASSES;
    tests/system/test_link_slow_consumer.py), and these tests count every message into the file."""
    with mock.patch.dict(os.environ, {"PICKBUS_QOS": "off"}), Node("simtraffic", bus, clock=False) as node:
        t = SimTraffic(node, **kw)
        _wait_matched(t)
        counts = t.run(seconds)
        time.sleep(0.3)
    return counts


# A check that uses nothing but the mcap reader and the descriptors stored in the file.
DECODE_ALONE = textwrap.dedent(r'''
    import json, sys
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
    from mcap.reader import make_reader
    out = {"counts": {}, "types": {}, "decoded": 0, "header_ok": 0, "header_msgs": 0}
    classes = {}
    with open(sys.argv[1], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        for ch in summary.channels.values():
            assert ch.schema_id != 0, f"channel {ch.topic} has no schema"
            sc = summary.schemas[ch.schema_id]
            assert sc.encoding == "protobuf" and ch.message_encoding == "protobuf", (ch.topic, sc.encoding)
            pool = descriptor_pool.DescriptorPool()
            fds = descriptor_pb2.FileDescriptorSet.FromString(sc.data)
            for fd in fds.file:
                pool.Add(fd)
            classes[ch.id] = message_factory.GetMessageClass(pool.FindMessageTypeByName(sc.name))
            out["types"][ch.topic] = sc.name
        for schema, ch, m in reader.iter_messages(log_time_order=False):
            msg = classes[ch.id]()
            msg.ParseFromString(m.data)
            assert msg.SerializeToString() == m.data or msg.ByteSize() == len(m.data)
            out["counts"][ch.topic] = out["counts"].get(ch.topic, 0) + 1
            out["decoded"] += 1
            if "header" in msg.DESCRIPTOR.fields_by_name and msg.DESCRIPTOR.fields_by_name["header"].message_type.full_name == "pickbus.v1.Header":
                out["header_msgs"] += 1
                h = msg.header
                if m.sequence == (h.seq & 0xFFFFFFFF) and (h.stamp_ns == 0 or m.publish_time == h.stamp_ns):
                    out["header_ok"] += 1
        meta = {md.name: dict(md.metadata) for md in reader.iter_metadata()}
    assert not any(name == "pickbus" or name.startswith("pickbus.") for name in sys.modules), "pickbus was imported"
    out["metadata"] = meta
    print(json.dumps(out))
''')


def decode_alone(path: Path) -> dict[str, Any]:
    r = subprocess.run([sys.executable, "-c", DECODE_ALONE, str(path)], capture_output=True, text=True, timeout=120,
                       cwd="/")
    assert r.returncode == 0, r.stderr
    out = last_json(r.stdout)
    assert out is not None, r.stdout[-2000:]
    return out


# --------------------------------------------------------------------------------------------
# end-to-end recording
# --------------------------------------------------------------------------------------------
@pytest.mark.realtime  # wall-clock traffic, and no sample may be dropped: run alone
def test_session_decodes_from_file_descriptors_alone(bus: BusConfig, tmp_path: Path) -> None:
    out = tmp_path / "session.mcap"
    rec = start_recorder(bus, out, "--time-source", "wall", "--seed", "42", "--strategy", "greedy",
                         "--world", str(WORLD))
    statuses: list[common_pb2.ServiceStatus] = []
    extra = {}
    with Node("extras", bus, clock=False) as node:
        sub = node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, lambda s: statuses.append(s),
                             service="recorder")
        live = node.live_services()
        det = node.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm="red")
        score = node.publisher(keys.SCORE, match_pb2.MatchScore)
        result = node.publisher(keys.COMMAND_RESULT, robot_pb2.CommandResult, arm="red")
        time.sleep(0.3)
        d = perception_pb2.BlockDetections(image_seq=3)
        b = d.detections.add(block_id="s1", confidence=0.9, kind=perception_pb2.STATIC)
        b.pose.position.x, b.pose.orientation.w = 0.5, 1.0
        for _ in range(3):
            det.put(d, frame_id="red/panda_link0")
        sc = match_pb2.MatchScore(match_time_s=10, duration_s=150)
        sc.teams.add(team="red", score=30, static_stacked=3)
        score.put(sc)
        score.put(match_pb2.MatchScore(match_time_s=150, duration_s=150, final=True))
        result.put(robot_pb2.CommandResult(command_id=4, accepted=False, code=robot_pb2.POSITION_LIMIT,
                                           message="joint 4 out of range", command_type="pickbus.v1.JointTarget"))
        extra = {keys.DETECTIONS.expr(bus.cell, arm="red"): 3, keys.SCORE.expr(bus.cell): 2,
                 keys.COMMAND_RESULT.expr(bus.cell, arm="red"): 1}
        counts = _traffic(bus, 1.5)
        time.sleep(1.2)  # at least one status
        sub.undeclare()
    assert "recorder" in live
    assert rec.stop() == 0, rec.log()[-3000:]
    counts.update(extra)

    got = decode_alone(out)
    for key, n in counts.items():
        assert got["counts"].get(key) == n, (key, n, got["counts"].get(key))
    assert got["header_ok"] == got["header_msgs"] > 0
    assert got["types"][keys.CAMERA_IMAGE.expr(bus.cell, arm="red")] == "pickbus.v1.CameraImage"
    # derived Foxglove channels, decodable like the rest
    assert got["types"][f"foxglove/image/robot/red/camera/image"] == "foxglove.CompressedImage"
    assert got["types"]["foxglove/tf/robot/blue/joint_state"] == "foxglove.FrameTransforms"
    assert got["types"]["foxglove/scene/sim/truth"] == "foxglove.SceneUpdate"
    assert got["types"]["foxglove/scene/perception/red/detections"] == "foxglove.SceneUpdate"
    assert got["types"]["foxglove/calibration/robot/red/camera/image"] == "foxglove.CameraCalibration"
    assert got["counts"]["foxglove/log"] >= 3  # 2 scores + 1 refusal (+ status changes)
    meta = got["metadata"]
    assert meta["pickbus"]["software_version"] == pickbus.__version__
    assert meta["pickbus"]["git_revision"] and meta["pickbus"]["cell"] == bus.cell
    assert meta["session"] == {"seed": "42", "strategy": "greedy"}
    assert meta["world"]["yaml"] == WORLD.read_text() and len(meta["world"]["sha256"]) == 64
    assert meta["sequence_gaps"]["_total_gaps"] == "0"
    assert meta["recorder_stats"]["dropped"] == "0" and meta["recorder_stats"]["seed_from_sim_truth"] == "7"
    # status counters while recording
    assert statuses, "no recorder status"
    c = {x.name: x.value for x in statuses[-1].counters}
    assert c["received"] > 0 and c["written"] > 0 and c["dropped"] == 0 and "queue_bytes" in c
    assert statuses[-1].phase == "recording"

    # pickbus inspect agrees
    r = run_cli("inspect", str(out), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    by_topic = {ch["topic"]: ch for ch in info["channels"]}
    for key, n in counts.items():
        assert by_topic[key]["count"] == n
    js = by_topic[keys.JOINT_STATE.expr(bus.cell, arm="red")]
    assert js["schema"] == "pickbus.v1.JointState" and 250 < js["rate_hz"] < 750 and js["seq"]["gaps"] == 0
    assert info["indexed"] and info["sequence_gaps"] == 0 and info["duration_s"] > 1.0
    assert info["metadata"]["session"]["seed"] == "42"
    assert run_cli("inspect", str(out)).returncode == 0
    assert run_cli("mcap", "check", str(out)).returncode == 0


def test_sequence_gaps_are_counted(bus: BusConfig, tmp_path: Path) -> None:
    out = tmp_path / "gaps.mcap"
    rec = start_recorder(bus, out, "--time-source", "wall", "--no-foxglove")
    key = keys.GRIPPER_STATE.expr(bus.cell, arm="red")
    with Node("gappy", bus, clock=False) as node:
        time.sleep(0.3)
        for seq in (1, 2, 3, 7, 8, 8, 9, 20):
            m = robot_pb2.GripperState(width=0.01)
            m.header.seq, m.header.stamp_ns = seq, 1000 + seq
            node.session.put(key, m.SerializeToString(), encoding=encoding_for(robot_pb2.GripperState))
        time.sleep(0.5)
    assert rec.stop() == 0
    info = json.loads(run_cli("inspect", str(out), "--json").stdout)
    ch = next(c for c in info["channels"] if c["topic"] == key)
    assert ch["count"] == 8
    assert ch["seq"]["gaps"] == 2 and ch["seq"]["missing"] == 3 + 10 and ch["seq"]["duplicates"] == 1
    assert info["sequence_gaps"] == 2 and info["gaps_source"] == "metadata"
    rescan = json.loads(run_cli("inspect", str(out), "--json", "--scan").stdout)
    assert rescan["sequence_gaps"] == 2 and rescan["gaps_source"] == "scan"


def test_log_time_follows_the_sim_clock(bus: BusConfig, tmp_path: Path) -> None:
    """The recorder starts before the sim (as in `pickbus match`): samples that arrive before the
    first clock are held and stamped with its time; the rest follow the (extrapolated) sim clock."""
    out = tmp_path / "sim.mcap"
    stop = threading.Event()
    rec = start_recorder(bus, out, "--no-foxglove")  # --time-source auto
    with Node("sim", bus, clock=False) as node:
        clock = node.publisher(keys.CLOCK, common_pb2.Clock)
        js = node.publisher(keys.JOINT_STATE, robot_pb2.JointState, arm="red")
        time.sleep(0.3)
        for _ in range(5):  # before the sim clock exists
            js.put(robot_pb2.JointState(position=[0.0] * 7))
        time.sleep(0.3)
        sim_ns = [5_000_000_000]

        def tick() -> None:
            clock.put(common_pb2.Clock(sim_time_ns=sim_ns[0], real_time_factor=1.0))
            while not stop.wait(0.005):
                sim_ns[0] += 5_000_000
                clock.put(common_pb2.Clock(sim_time_ns=sim_ns[0], real_time_factor=1.0))

        th = threading.Thread(target=tick, daemon=True)
        th.start()
        time.sleep(0.2)
        for _ in range(200):
            m = robot_pb2.JointState(position=[0.0] * 7)
            m.header.stamp_ns = sim_ns[0]
            js.put(m)
            time.sleep(0.002)
        time.sleep(0.3)
        stop.set()
        th.join()
    assert rec.stop() == 0
    from mcap.reader import make_reader

    with open(out, "rb") as f:
        r = make_reader(f)
        meta = {m.name: dict(m.metadata) for m in r.iter_metadata()}
        assert meta["pickbus"]["time_source"] == "sim" and meta["pickbus"]["first_sim_ns"] == "5000000000"
        times = []
        for _s, ch, rec_msg in r.iter_messages(topics=[keys.JOINT_STATE.expr(bus.cell, arm="red")]):
            if rec_msg.sequence > 5:
                assert abs(rec_msg.log_time - rec_msg.publish_time) < 200_000_000  # received within ~a tick
            times.append(rec_msg.log_time)
    assert len(times) == 205
    assert times[:5] == [5_000_000_000] * 5                       # held, then stamped with the first tick
    assert times == sorted(times) and 5e9 <= times[-1] < 1e11     # sim time, not wall time
    assert times[-1] - times[5] > 300_000_000


def test_sigkill_leaves_a_recoverable_file(bus: BusConfig, tmp_path: Path) -> None:
    out = tmp_path / "killed.mcap"
    rec = start_recorder(bus, out, "--time-source", "wall", "--chunk-s", "0.2", "--chunk-mb", "1")
    counts = _traffic(bus, 1.2)
    deadline = time.monotonic() + 10
    while out.stat().st_size < 20_000_000 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    rec.popen.send_signal(signal.SIGKILL)
    rec.popen.wait(10)
    # the raw file: no summary, complete chunks readable
    info = json.loads(run_cli("inspect", str(out), "--json").stdout)
    assert info["indexed"] is False and info["message_count"] > 0
    assert run_cli("mcap", "check", str(out)).returncode == 1
    fixed = tmp_path / "fixed.mcap"
    r = run_cli("mcap", "recover", str(out), str(fixed), "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert rep["messages"] > 0 and rep["chunks_bad"] == 0
    assert run_cli("mcap", "check", str(fixed)).returncode == 0
    got = decode_alone(fixed)
    image_key = keys.CAMERA_IMAGE.expr(bus.cell, arm="red")
    assert 0 < got["counts"].get(image_key, 0) <= counts[image_key]
    for key, n in got["counts"].items():
        if key in counts:
            assert n <= counts[key]
    meta = got["metadata"]
    assert meta["recovery"]["chunks_ok"] == str(rep["chunks_ok"])
    assert meta["sequence_gaps"]["_total_gaps"] == "0"   # complete chunks = gap-free prefixes
    assert meta["pickbus"]["software_version"] == pickbus.__version__
    # recovering again refuses to overwrite
    assert run_cli("mcap", "recover", str(out), str(fixed)).returncode == 2


def test_refuses_to_overwrite_and_reports_unwritable_paths(tmp_path: Path, bus: BusConfig) -> None:
    existing = tmp_path / "exists.mcap"
    existing.write_bytes(b"precious")
    env = proc_env(bus)
    r = subprocess.run([*CLI, "record", "-o", str(existing)], capture_output=True, text=True, env=env, timeout=30)
    assert r.returncode == 2 and "refusing to overwrite" in r.stderr
    assert existing.read_bytes() == b"precious"
    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    r = subprocess.run([*CLI, "record", "-o", str(blocker / "sub" / "x.mcap")], capture_output=True, text=True,
                       env=env, timeout=30)
    assert r.returncode == 2 and "cannot create" in r.stderr and str(blocker) in r.stderr


@pytest.mark.skipif(shutil.which("prlimit") is None, reason="needs prlimit (util-linux)")
def test_full_disk_gives_a_clear_error_and_a_valid_file(bus: BusConfig, tmp_path: Path) -> None:
    out = tmp_path / "full.mcap"
    limit = 6_000_000  # RLIMIT_FSIZE: writes past 6 MB fail with EFBIG, like a full disk
    rec = start_recorder(bus, out, "--time-source", "wall", "--chunk-mb", "0.5", "--no-foxglove",
                         prefix=["prlimit", f"--fsize={limit}", "--"])
    _traffic(bus, 0.6, arms=("red",), joint_hz=100, clock_hz=0, truth_hz=0, status_hz=0, gripper_hz=0)
    rec.popen.wait(15)
    assert rec.popen.returncode == 3, rec.log()[-2000:]
    assert "disk full" in rec.log()
    assert out.stat().st_size <= limit
    # nothing written is corrupted: either indexed and valid, or (if even the summary did not fit)
    # a clean prefix that recover turns into a valid file
    if run_cli("mcap", "check", str(out)).returncode != 0:
        fixed = tmp_path / "fixed.mcap"
        assert run_cli("mcap", "recover", str(out), str(fixed)).returncode == 0
        out = fixed
    got = decode_alone(out)
    assert got["counts"].get(keys.CAMERA_IMAGE.expr(bus.cell, arm="red"), 0) >= 2


def test_rotation_by_size(bus: BusConfig, tmp_path: Path) -> None:
    out = tmp_path / "rot.mcap"
    rec = start_recorder(bus, out, "--time-source", "wall", "--split-mb", "12", "--chunk-mb", "1", "--no-foxglove")
    counts = _traffic(bus, 1.0, arms=("red", "blue"), truth_hz=0)
    time.sleep(0.5)
    assert rec.stop() == 0
    files = sorted(tmp_path.glob("rot_*.mcap"))
    assert len(files) >= 3 and not out.exists()
    total: dict[str, int] = {}
    for f in files:
        got = decode_alone(f)  # every file stands alone: its own schemas, channels, metadata
        assert got["metadata"]["pickbus"]["software_version"] == pickbus.__version__
        for k, n in got["counts"].items():
            total[k] = total.get(k, 0) + n
    for key, n in counts.items():
        assert total.get(key) == n, key


def test_rotation_by_duration_in_process(tmp_path: Path) -> None:
    """The writer path without a bus: rotation every 0.5 s of log time, counts kept across files."""
    from services.recorder.options import RecorderOptions
    from services.recorder.recorder import Recorder

    rec = Recorder(RecorderOptions(output=tmp_path / "dur.mcap", cell="c", split_s=0.5, foxglove=False),
                   RecvClock("wall"))
    rec.start()
    enc = "application/protobuf;pickbus.v1.JointState"
    for i in range(200):  # 2 s at 100 Hz
        m = robot_pb2.JointState(position=[i * 1e-3] * 7)
        m.header.seq, m.header.stamp_ns = i + 1, 1_000_000_000 + i * 10_000_000
        assert rec.queue.put(("pickbus/c/robot/red/joint_state", enc, m.header.stamp_ns, m.SerializeToString(),
                              False), 100, 1.0)
    stats = rec.close()
    assert stats["written"] == 200 and stats["dropped"] == 0
    files = sorted(tmp_path.glob("dur_*.mcap"))
    assert len(files) == 4 and files == rec.files
    counts = [decode_alone(f)["counts"]["pickbus/c/robot/red/joint_state"] for f in files]
    assert counts == [50, 50, 50, 50]
    gaps = [json.loads(decode_alone(f)["metadata"]["sequence_gaps"]["pickbus/c/robot/red/joint_state"])
            for f in files]
    assert [g["gaps"] for g in gaps] == [0, 0, 0, 0] and gaps[-1]["last_seq"] == 200
