"""``pickbus view``: the live bus in the Foxglove app (see the package docstring).

Settings: :class:`.settings.ViewSettings` (flags, else ``PICKBUS_VIEW_*`` variables). The server binds 127.0.0.1 unless
``--host`` says otherwise (it has no authentication: expose it through an SSH tunnel, not a LAN).
"""

from __future__ import annotations

import argparse
import sys
import threading
import time

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, ServerListener

from pickbus.bus import keys
from pickbus.log import kv
from pickbus.service import ServiceRuntime
from pickbus.v1 import common_pb2
from pickbus.viz.foxglove import FoxgloveDeriver, default_world_path, load_world

from .live import LiveView
from .settings import ViewSettings

__all__ = ["HELP", "add_arguments", "run", "subscriptions"]

HELP = "Serve the live bus to the Foxglove app (WebSocket, foxglove-sdk): arm TF, cameras, detections, score, logs."


#: the settings this verb reads (``pickbus config``)
SETTINGS = ViewSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    ViewSettings.add_arguments(parser)


def subscriptions(cell: str) -> list[str]:
    """The key expressions the view subscribes to (what the derivation uses; never ``sim/truth``)."""
    arm_rows = (keys.JOINT_STATE, keys.CAMERA_IMAGE, keys.COMMAND_RESULT, keys.ROBOT_STATUS,
                keys.DETECTIONS, keys.DEBUG_IMAGE, keys.STRATEGY_TF)
    return ([row.expr(cell, arm="*") for row in arm_rows]
            + [keys.SCORE.expr(cell), keys.MATCH_EVENTS.expr(cell), keys.SERVICE_STATUS.expr(cell, service="*")])


def derived_channels(cell: str, deriver: FoxgloveDeriver, arms: tuple[str, ...] = keys.ARMS) -> list[tuple[str, str]]:
    """The derived channels (topic, full type name) every arm of ``cell`` gets, and the log: made
    before the server serves (:meth:`.live.LiveView.prepare`)."""
    samples = [(row.expr(cell, arm=arm), row.msg_type) for arm in arms
               for row in (keys.CAMERA_IMAGE, keys.JOINT_STATE, keys.DETECTIONS)]
    samples.append((keys.SCORE.expr(cell), keys.SCORE.msg_type))
    return [c for key, type_name in samples for c in deriver.channels(key, type_name)]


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


def run(ns: argparse.Namespace) -> int:
    args = ViewSettings.from_args(ns)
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
        live = LiveView(deriver, ctx, rt.node.clock.now_ns)
        live.prepare(derived_channels(rt.node.cell, deriver))   # before any client can connect
        try:
            server = foxglove.start_server(name=f"pickbus {rt.node.cell}", host=args.host, port=args.port,
                                           capabilities=[Capability.Time], server_listener=clients, context=ctx)
        except Exception as exc:  # the port is taken, the address is not ours, ...
            rt.log.error("cannot serve", extra=kv(host=args.host, port=args.port, error=str(exc)))
            print(f"pickbus view: error: cannot listen on {args.host}:{args.port}: {exc}", file=sys.stderr)
            live.close()
            return 2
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
