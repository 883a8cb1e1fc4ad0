"""``pickbus view``: the live bus in Foxglove over its WebSocket protocol (real router, real sim with
its rendered camera, the view as its own process).

A WebSocket client (the ``websockets`` package) connects with the Foxglove subprotocol, reads the
advertised channels, subscribes to the arm camera's image and calibration and the arm's frame
transforms, and decodes each message with the schema the server advertised (a FileDescriptorSet
in a fresh descriptor pool: the client needs nothing from this repository). Detections and a score
published by the test come back as a scene and a log line. The server listens on 127.0.0.1 only,
never subscribes to ``sim/truth``, and stops cleanly on SIGTERM.
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import sys
import time
from pathlib import Path
from typing import Any, Iterator

import cv2
import numpy as np
import pytest
import websockets
from websockets.typing import Subprotocol
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.testing.procs import Proc, proc_env, start_proc
from pickbus.v1 import match_pb2, perception_pb2, sim_pb2
from pickbus.viz.layout import layout_json, topics

CLI = [sys.executable, "-m", "pickbus.cli.main"]
ARM = "blue"
IMAGE = f"foxglove/image/robot/{ARM}/camera/image"
CALIB = f"foxglove/calibration/robot/{ARM}/camera/image"
TF = f"foxglove/tf/robot/{ARM}/joint_state"
SCENE = f"foxglove/scene/perception/{ARM}/detections"
LOG = "foxglove/log"
WANTED = (IMAGE, CALIB, TF, SCENE, LOG)


@pytest.fixture(scope="module")
def cell_view(router: str) -> Iterator[dict[str, Any]]:
    bus = BusConfig(cell="viewtest", connect=(router,))
    env = proc_env(bus)
    port = free_port()
    sim = start_proc("sim", [*CLI, "sim", "--teams", ARM, "--speed", "1", "--seed", "1"], env)
    view = start_proc("view", [*CLI, "view", "--port", str(port), "--image-hz", "5"], env)
    node = Node("view-test", bus)
    try:
        yield {"bus": bus, "port": port, "sim": sim, "view": view, "node": node}
    finally:
        node.close()
        view.stop()
        sim.stop()


def _decoder(channel: dict[str, Any]) -> type[Message]:
    """The message class of an advertised protobuf channel, built from its schema alone."""
    assert channel["encoding"] == "protobuf" and channel["schemaEncoding"] == "protobuf", channel
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def _has_score(logs: list[Message]) -> bool:
    return any(str(getattr(m, "message", "")).startswith("score") for m in logs)


async def _session(port: int, publish: Any, timeout_s: float) -> tuple[str, dict[str, list[Message]], set[str]]:
    """Connect, subscribe to WANTED when advertised, collect decoded messages until each has some."""
    got: dict[str, list[Message]] = {t: [] for t in WANTED}
    channels: dict[int, dict[str, Any]] = {}
    subs: dict[int, str] = {}
    async with websockets.connect(f"ws://127.0.0.1:{port}", subprotocols=[Subprotocol("foxglove.sdk.v1")],
                                  max_size=None, open_timeout=20) as ws:
        proto = str(ws.subprotocol)
        deadline = time.monotonic() + timeout_s
        next_publish = 0.0
        while time.monotonic() < deadline and not (all(got.values()) and _has_score(got[LOG])):
            if time.monotonic() > next_publish:  # the test's own detections and score, once a second
                publish()
                next_publish = time.monotonic() + 1.0
            try:
                raw = await asyncio.wait_for(ws.recv(), 1.0)
            except asyncio.TimeoutError:
                continue
            if isinstance(raw, str):
                msg = json.loads(raw)
                if msg.get("op") == "advertise":
                    new = []
                    for ch in msg["channels"]:
                        channels[ch["id"]] = ch
                        if ch["topic"] in WANTED and ch["topic"] not in subs.values():
                            new.append({"id": len(subs) + 1, "channelId": ch["id"]})
                            subs[len(subs) + 1] = ch["topic"]
                    if new:
                        await ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))
                continue
            if raw[0] != 0x01:  # messageData: op, subscription id u32, log time u64, payload
                continue
            sub_id, _t = struct.unpack_from("<IQ", raw, 1)
            topic = subs[sub_id]
            ch = next(c for c in channels.values() if c["topic"] == topic)
            got[topic].append(_decoder(ch).FromString(raw[13:]))
    return proto, got, {c["topic"] for c in channels.values()}


@pytest.fixture(scope="module")
def received(cell_view: dict[str, Any]) -> dict[str, Any]:
    node: Node = cell_view["node"]
    assert node.clock.wait_for_sim(120.0), cell_view["sim"].log()[-2000:]
    dets = node.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=ARM)
    score = node.publisher(keys.SCORE, match_pb2.MatchScore)

    def publish() -> None:
        d = perception_pb2.BlockDetections()
        b = d.detections.add(block_id="static_blue_1", kind=perception_pb2.STATIC, confidence=0.9, up_face="+z")
        b.pose.position.x, b.pose.position.y, b.pose.position.z = 0.5, 0.1, 0.2254
        b.pose.orientation.w = 1.0
        dets.put(d, frame_id=f"{ARM}/panda_link0")
        s = match_pb2.MatchScore(match_time_s=node.clock.now(), duration_s=240.0)
        s.teams.add(team=ARM, score=1234.0, static_stacked=1)
        score.put(s)

    probe = node.publisher(keys.SIM_TRUTH, sim_pb2.SimTruth)  # never put: asks who subscribes
    proto, got, advertised = asyncio.run(_session(cell_view["port"], publish, 90.0))
    if not got[IMAGE]:
        # foxglove-sdk 0.30.3 refuses a subscription to a channel made while the client is connected
        # ("attempted to subscribe to unknown channel"): the view now makes every arm's derived
        # channels before it serves (services/viewer/service.py, derived_channels), which ended it
        # here (before: 2 of 13 runs beside two CPU burners waited out these 90 s; after: 0 of 10). A
        # second session, the user's reconnect, stays as the defence; the first one's other channels count.
        proto, again, advertised2 = asyncio.run(_session(cell_view["port"], publish, 60.0))
        got = {t: got[t] + again[t] for t in got}
        advertised |= advertised2
    live = node.live_services()
    return {"proto": proto, "got": got, "advertised": advertised, "truth_subscribed": probe.has_subscribers(),
            "live": live}


def test_the_camera_and_arm_frames_decode_with_the_advertised_schemas(cell_view: dict[str, Any],
                                                                      received: dict[str, Any]) -> None:
    got = received["got"]
    assert received["proto"] == "foxglove.sdk.v1"
    assert all(got[t] for t in (IMAGE, CALIB, TF)), ({t: len(v) for t, v in got.items()},
                                                     cell_view["view"].log()[-3000:])
    img = got[IMAGE][-1]
    assert img.DESCRIPTOR.full_name == "foxglove.CompressedImage" and img.format == "jpeg"
    px = cv2.imdecode(np.frombuffer(img.data, np.uint8), cv2.IMREAD_COLOR)
    assert px is not None and px.shape == (448, 800, 3) and float(px.std()) > 5.0  # a rendered scene
    cal = got[CALIB][-1]
    assert (cal.width, cal.height) == (800, 448) and cal.K[0] > 100 and cal.frame_id == img.frame_id
    tf = got[TF][-1]
    edges = {(t.parent_frame_id, t.child_frame_id): t for t in tf.transforms}
    assert ("world", f"{ARM}/panda_link0") in edges
    tcp = edges[(f"{ARM}/panda_link0", f"{ARM}/tcp")]
    # the Panda's TCP at the neutral pose: in front of the base, above the table
    assert 0.2 < tcp.translation.x < 0.8 and 0.2 < tcp.translation.z < 0.9, tcp


def test_detections_become_a_scene_and_the_score_a_log_line(received: dict[str, Any]) -> None:
    got = received["got"]
    scene = got[SCENE][-1]
    ent = scene.entities[0]
    assert ent.id == f"{ARM}/detected/static_blue_1" and ent.frame_id == f"{ARM}/panda_link0"
    assert ent.cubes[0].pose.position.x == pytest.approx(0.5) and ent.cubes[0].size.x == pytest.approx(0.0508)
    assert any("score" in m.message and f"{ARM}=1234" in m.message for m in got[LOG]), [m.message for m in got[LOG]]


def test_the_view_is_a_service_on_loopback_only_and_never_reads_truth(cell_view: dict[str, Any],
                                                                      received: dict[str, Any]) -> None:
    assert "view" in received["live"], received["live"]
    assert not received["truth_subscribed"], "the view subscribes to sim/truth"
    port = cell_view["port"]
    listening = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            if state == "0A" and int(local.rsplit(":", 1)[1], 16) == port:
                listening.append(local.rsplit(":", 1)[0])
    assert listening == ["0100007F"], listening  # 127.0.0.1, nothing else
    view: Proc = cell_view["view"]
    assert view.stop() == 0, view.log()[-2000:]


def test_the_shipped_layout_shows_what_the_view_serves(received: dict[str, Any]) -> None:
    shipped = Path(__file__).resolve().parents[2] / "foxglove" / "pickbus-layout.json"
    assert shipped.read_text() == layout_json(), "regenerate: python -m pickbus.viz.layout > " + str(shipped)
    shown = topics(cell="viewtest", arm=ARM)
    shown.pop("truth")  # ground truth: in recordings only, never served live
    missing = set(shown.values()) - received["advertised"]
    assert not missing, (missing, sorted(received["advertised"]))
