"""A slow consumer on the compute host delays nobody's commands.

Two routers meshed only through a real ``toxiproxy-server`` (:class:`pickbus.testing.link.RouterLink`,
the ``clean`` link, the deployment's link settings; the compute router without shared memory, as
two hosts have none). On the robot host's router A: a synthetic cell process (both arms behind the
real bridge arm channel, joint state at 500 Hz, two cameras at 30 Hz of raw RGB8, 1 MB an image, so
the queue towards a stalled reader fills within a second). On the compute host's router B: a badly
behaved image consumer, a raw Zenoh subscriber that sleeps 1 s in its own callback for every image
(so its session stops reading and the router's queue towards it fills), and this test's controller, which holds the red arm's lease and sends
joint targets one at a time, each timed from the put to its ``command_result``.

Every target is answered, accepted, and none waits for the slow consumer: each round trip stays
under half the consumer's second per image (with images queued BLOCK behind it, a command result
would wait for that second). The consumer really was slow and in the path: it took images at
about one a second. (With the traffic classes off, ``PICKBUS_QOS=off``: every key BLOCK, the
control path stalls within the run: measured, target 67 of 80 never answered.)
"""

from __future__ import annotations

import os
import threading
import time
from typing import Iterator, NamedTuple

import numpy as np
import pytest
import zenoh

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.client.lease import Lease
from pickbus.testing.link import RouterLink, start_routers
from pickbus.testing.procs import Proc, start_proc
from pickbus.testing.synthetic_cell import process_argv
from pickbus.testing.toxiproxy import MAKE_TARGET, VERSION, ToxiproxyServer, find_binary
from pickbus.v1 import robot_pb2
from pickbus.world.config import load_world

CELL = "slowlink"
ARM = "red"
SLOW_S = 1.0       #: the consumer's time per image
TARGETS = 80
BOUND_S = SLOW_S / 2
JPEG_QUALITY = 0   #: raw RGB8, 1 MB an image: the queue towards the slow consumer fills in a second

pytestmark = [pytest.mark.realtime,
              pytest.mark.skipif(find_binary() is None,
                                 reason=f"toxiproxy-server {VERSION} is not built: run `{MAKE_TARGET}` "
                                        f"(`make test` builds it)")]


class Rig(NamedTuple):
    robot: str     # router A's endpoint
    compute: str   # router B's endpoint
    procs: dict[str, Proc]


@pytest.fixture
def rig() -> Iterator[Rig]:
    a, b = f"tcp/127.0.0.1:{free_port()}", f"tcp/127.0.0.1:{free_port()}"
    procs: dict[str, Proc] = {}
    with ToxiproxyServer() as tp:
        link = RouterLink(tp, robot=a, compute=b)
        env = {**os.environ, "PICKBUS_LOG_FORMAT": "json"}
        try:
            procs.update(start_routers(link, a, b, CELL, env))
            procs["cell"] = start_proc("slowlink-cell", process_argv(a, CELL, jpeg_quality=JPEG_QUALITY), env)
            yield Rig(a, b, procs)
        finally:
            for p in procs.values():
                p.stop()
    assert all(p.popen.returncode in (0, -15) for p in procs.values()), \
        {n: (p.popen.returncode, str(p.log_path)) for n, p in procs.items()}


def _slow_consumer(router: str, done: threading.Event) -> tuple[zenoh.Session, list[float]]:
    """A raw Zenoh subscriber on ``router`` sleeping SLOW_S in its callback per image until ``done``
    (then it takes the backlog at once: closing its session waits for every queued callback, a
    second each, which kept the test's process alive for 4 min after it passed)."""
    conf = BusConfig(cell=CELL, connect=(router,), shared_memory=False)
    session = zenoh.open(zenoh.Config.from_json5(conf.zenoh_json()))
    got: list[float] = []

    def on_image(_sample: zenoh.Sample) -> None:
        got.append(time.monotonic())
        done.wait(SLOW_S)

    session.declare_subscriber(keys.CAMERA_IMAGE.expr(CELL, arm="*"), on_image)
    return session, got


def test_a_slow_consumer_delays_no_command_result(rig: Rig) -> None:
    control = Node("slowlink-control", BusConfig(cell=CELL, connect=(rig.compute,)), clock=False)
    results: dict[int, robot_pb2.CommandResult] = {}
    answered = threading.Condition()

    def on_result(r: robot_pb2.CommandResult) -> None:
        with answered:
            results[r.command_id] = r
            answered.notify_all()

    control.subscribe(keys.COMMAND_RESULT, robot_pb2.CommandResult, on_result, arm=ARM)
    pub = control.publisher(keys.JOINT_TARGET, robot_pb2.JointTarget, arm=ARM)
    q0 = np.asarray(load_world().panda.neutral, dtype=float)
    done = threading.Event()
    session, got = _slow_consumer(rig.compute, done)
    try:
        lease = Lease(control, ARM, timeout_s=2.0)
        deadline = time.monotonic() + 60.0
        lid = ""
        while not lid:   # the cell across the link, its lease answered
            try:
                lid = lease.ensure()
            except Exception:
                assert time.monotonic() < deadline, f"no lease across the link; logs {rig.procs['cell'].log_path}"
                time.sleep(0.5)
        while len(got) < 2:   # the slow consumer is in the path: images reach it
            assert time.monotonic() < deadline, "no image reached the slow consumer"
            time.sleep(0.1)
        rtts: list[float] = []
        for i in range(1, TARGETS + 1):
            q = q0 + np.array([0.05 * (i % 2), 0, 0, 0, 0, 0, 0])
            t0 = time.monotonic()
            pub.put(robot_pb2.JointTarget(command_id=i, position=q.tolist(), velocity_scale=0.3, lease=lid))
            with answered:
                answered.wait_for(lambda: i in results, timeout=10.0)
            assert i in results, f"target {i} never answered"
            assert results[i].accepted, results[i]
            rtts.append(time.monotonic() - t0)
            time.sleep(0.05)
        taken = list(got)
        rate = (len(taken) - 1) / (taken[-1] - taken[0]) if len(taken) > 1 else 0.0
        print(f"control round trip with a 1 s-per-image consumer on B: median {np.median(rtts) * 1e3:.1f} ms, "
              f"max {max(rtts) * 1e3:.1f} ms over {len(rtts)}; the consumer took {rate:.2f} images/s")
        assert max(rtts) < BOUND_S, f"a command result waited behind the slow consumer: {max(rtts):.3f} s"
        assert rate < 2.0 / SLOW_S, f"the consumer was not slow ({rate:.2f} images/s)"
    finally:
        done.set()
        session.close()
        control.close()
