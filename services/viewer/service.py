"""``pickbus view``: the live bus in the Foxglove app (see the package docstring).

Flags fall back to ``PICKBUS_VIEW_*`` environment variables. The server binds 127.0.0.1 unless
``--host`` says otherwise (it has no authentication: expose it through an SSH tunnel, not a LAN).
"""

from __future__ import annotations

import argparse
import os
import sys
import threading
import time

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from pickbus.bus import keys
from pickbus.log import kv
from pickbus.service import ServiceRuntime, add_bus_args
from pickbus.v1 import common_pb2
from pickbus.viz.foxglove import FoxgloveDeriver, default_world_path, load_world

from .live import LiveView

__all__ = ["HELP", "add_arguments", "run", "subscriptions"]

HELP = "Serve the live bus to the Foxglove app (WebSocket, foxglove-sdk): arm TF, cameras, detections, score, logs."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_bus_args(parser)
    g = parser.add_argument_group("view")
    g.add_argument("--port", type=int, default=int(os.environ.get("PICKBUS_VIEW_PORT", "8765")),
                   help="WebSocket port (env PICKBUS_VIEW_PORT, default %(default)s)")
    g.add_argument("--host", default=os.environ.get("PICKBUS_VIEW_HOST", "127.0.0.1"),
                   help="address to bind (env PICKBUS_VIEW_HOST, default %(default)s: this machine only)")
    g.add_argument("--world", default=os.environ.get("PICKBUS_WORLD") or None,
                   help="world config YAML (robot bases, block size; default the packaged challenge world)")
    g.add_argument("--image-hz", type=float, default=float(os.environ.get("PICKBUS_VIEW_IMAGE_HZ", "10")),
                   help="camera images per camera and bus second (0 = every image; env PICKBUS_VIEW_IMAGE_HZ)")
    g.add_argument("--tf-hz", type=float, default=30.0, help="arm link frames per arm and bus second (0 = all)")
    g.add_argument("--jpeg-quality", type=int, default=70)


def subscriptions(cell: str) -> list[str]:
    """The key expressions the view subscribes to (what the derivation uses; never ``sim/truth``)."""
    arm_rows = (keys.JOINT_STATE, keys.CAMERA_IMAGE, keys.COMMAND_RESULT, keys.ROBOT_STATUS,
                keys.DETECTIONS, keys.DEBUG_IMAGE, keys.STRATEGY_TF)
    return ([row.expr(cell, arm="*") for row in arm_rows]
            + [keys.SCORE.expr(cell), keys.MATCH_EVENTS.expr(cell), keys.SERVICE_STATUS.expr(cell, service="*")])


class _Clients(ServerListener):
    """The server listener: counts subscriptions (the ``subscriptions`` status counter)."""

    def __init__(self) -> None:
        self.subscriptions = 0
        self._lock = threading.Lock()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self.subscriptions += 1

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        with self._lock:
            self.subscriptions = max(0, self.subscriptions - 1)


def run(args: argparse.Namespace) -> int:
    world = load_world(args.world) if args.world else load_world(default_world_path())
    deriver = FoxgloveDeriver(world, image_format="jpeg", jpeg_quality=args.jpeg_quality,
                              image_hz=args.image_hz, tf_hz=args.tf_hz)
    holder: list[ServiceRuntime] = []
    live_holder: list[LiveView] = []
    clients = _Clients()

    def status() -> common_pb2.ServiceStatus:
        extra = dict(live_holder[0].counts) if live_holder else {}
        extra["subscriptions"] = clients.subscriptions
        return holder[0].node.status_message(phase="serving" if live_holder else "starting", extra=extra.items())

    with ServiceRuntime("view", args, status_fn=status) as rt:
        holder.append(rt)
        ctx = foxglove.Context()
        try:
            server = foxglove.start_server(name=f"pickbus {rt.node.cell}", host=args.host, port=args.port,
                                           capabilities=[Capability.Time], server_listener=clients, context=ctx)
        except Exception as exc:  # the port is taken, the address is not ours, ...
            rt.log.error("cannot serve", extra=kv(host=args.host, port=args.port, error=str(exc)))
            print(f"pickbus view: error: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
            return 2
        live = LiveView(deriver, ctx, rt.node.clock.now_ns)
        last_tick = [0.0]

        def tick(bus_ns: int) -> None:
            now = time.monotonic()
            if now - last_tick[0] >= 0.1:
                last_tick[0] = now
                server.broadcast_time(max(0, bus_ns))

        live.on_tick = tick
        live.start()
        live_holder.append(live)
        subs = [rt.node.session.declare_subscriber(k, live.on_sample) for k in subscriptions(rt.node.cell)]
        rt.log.info("serving", extra=kv(url=f"ws://{args.host}:{server.port}", cell=rt.node.cell))
        rt.wait()
        for s in subs:
            s.undeclare()
        live.close()
        server.stop()
    return 0
