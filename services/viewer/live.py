"""The live view's pipeline: bus samples -> a bounded queue -> one worker thread that derives the
Foxglove channels (:class:`pickbus.viz.foxglove.FoxgloveDeriver`, the recorder's code) and logs them
to the Foxglove SDK's channels, which the WebSocket server advertises to the app.

The Zenoh callback only decimates (the deriver's :meth:`~FoxgloveDeriver.plan`, per key, bus time)
and enqueues; the queue drops its oldest sample when full (counted ``dropped``). A camera image is
JPEG-encoded only while some client subscribes to its image channel (``image_skipped`` otherwise;
its calibration and camera transform are still sent). Messages are logged with the bus time as
their log time; the server's time (``Capability.Time``) follows the bus clock, so a sim running
faster than real time is shown in sim time.
"""

from __future__ import annotations

import collections
import logging
import threading
from typing import Callable, Iterable

import foxglove
import zenoh
from google.protobuf.message import DecodeError, Message

from pickbus.bus.wire import descriptor_for, file_descriptor_set, parse_encoding
from pickbus.log import kv
from pickbus.viz.foxglove import FoxgloveDeriver

__all__ = ["LiveView", "PASSTHROUGH_TYPES"]

_log = logging.getLogger("pickbus.view")

#: Types forwarded unchanged on their bus key (as in a recording): the score (the layout plots it),
#: perception's annotated camera image (already a ``foxglove.CompressedImage``) and a course
#: script's broadcast frames (``foxglove.FrameTransforms`` on ``strategy/<arm>/tf``).
PASSTHROUGH_TYPES = frozenset({"pickbus.v1.MatchScore", "foxglove.CompressedImage", "foxglove.FrameTransforms"})
_IMAGE_TOPIC = "foxglove/image/"


class LiveView:
    """Derives and logs to ``context``'s channels (one per topic, protobuf schema from the pool).

    now_ns: the bus clock (ns) used as decimation time and log time. queue_max: samples held
    between the callback and the worker (oldest dropped).
    """

    def __init__(self, deriver: FoxgloveDeriver, context: foxglove.Context, now_ns: Callable[[], int],
                 queue_max: int = 64) -> None:
        self.deriver = deriver
        self.context = context
        self.now_ns = now_ns
        self.counts: collections.Counter[str] = collections.Counter()
        self._channels: dict[str, foxglove.Channel] = {}
        self._q: collections.deque[tuple[str, str, int, bytes, bool, bool, bool]] = collections.deque()
        self._max = queue_max
        self._cond = threading.Condition()
        self._plan_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="view-derive", daemon=True)
        self.on_tick: Callable[[int], None] | None = None  # called about 10x per wall s with bus time

    # -- input (Zenoh callback) --------------------------------------------------------------
    def on_sample(self, sample: zenoh.Sample) -> None:
        """The Zenoh callback: decimate, enqueue. Never raises."""
        try:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            _mime, type_name = parse_encoding(str(sample.encoding))
            key = str(sample.key_expr)
            t = self.now_ns()
            raw = type_name in PASSTHROUGH_TYPES
            go = with_image = False
            if FoxgloveDeriver.wants(type_name):
                with self._plan_lock:
                    go, with_image = self.deriver.plan(key, type_name, t)
            elif not raw:
                return
            self.counts["received"] += 1
            if not (go or raw):
                return
            if with_image and not self._subscribed(_IMAGE_TOPIC + self.deriver.rel(key)):
                with_image = False
                self.counts["image_skipped"] += 1
            with self._cond:
                if len(self._q) >= self._max:
                    self._q.popleft()
                    self.counts["dropped"] += 1
                self._q.append((key, type_name, t, sample.payload.to_bytes(), raw, go, with_image))
                self._cond.notify()
        except Exception as exc:  # never kill the Zenoh thread
            self.counts["callback_error"] += 1
            _log.warning("callback failed", extra=kv(error=repr(exc)))

    def _subscribed(self, topic: str) -> bool:
        """Whether a client subscribes to ``topic``; True before the channel exists (so it is made)."""
        ch = self._channels.get(topic)
        return ch is None or ch.has_sinks()

    # -- worker ------------------------------------------------------------------------------
    def start(self) -> None:
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            with self._cond:
                if not self._q:
                    self._cond.wait(0.1)
                item = self._q.popleft() if self._q else None
            if self.on_tick is not None:
                self.on_tick(self.now_ns())
            if item is not None:
                self._handle(*item)

    def _handle(self, key: str, type_name: str, t: int, data: bytes, raw: bool, derive: bool,
                with_image: bool) -> None:
        """Forward (``raw``) and/or derive (``derive``, the image only ``with_image``) one sample."""
        if raw:
            self._log_raw(key, type_name, t, data)
        if not derive:
            return
        try:
            derived = self.deriver.derive(key, type_name, t, data, with_image)
        except DecodeError:  # bytes that are not the type their encoding names: a reject, not a bug
            self.counts["decode_error"] += 1
            return
        except Exception as exc:
            self.counts["derive_error"] += 1
            _log.debug("derive failed", extra=kv(key=key, error=repr(exc)))
            return
        for topic, msg in derived:
            self._log_msg(topic, msg, t)

    def _log_msg(self, topic: str, msg: Message, t: int) -> None:
        self._log_raw(topic, str(msg.DESCRIPTOR.full_name), t, msg.SerializeToString(), derived=True)

    def prepare(self, channels: Iterable[tuple[str, str]]) -> None:
        """Make the derived channels (topic, full type name) known ahead, before a client connects:
        foxglove-sdk 0.30.3 refuses a client's subscription to a channel made while that client is
        connected a moment after advertising it to it ("attempted to subscribe to unknown channel"),
        and the client then gets none of its messages (seen for the camera image, 2 of 4 loaded runs)."""
        for topic, type_name in channels:
            self._channel(topic, type_name, derived=True)

    def _channel(self, topic: str, type_name: str, derived: bool) -> "foxglove.Channel | None":
        """The channel of ``topic``, made on first use (None: a type without a descriptor)."""
        ch = self._channels.get(topic)
        if ch is None:
            desc = descriptor_for(type_name)
            if desc is None:
                return None
            schema = foxglove.Schema(name=type_name, encoding="protobuf", data=file_descriptor_set(desc))
            ch = self._channels[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="protobuf", context=self.context,
                metadata={"derived": "true" if derived else "false"})
            _log.info("channel", extra=kv(topic=topic, type=type_name))
        return ch

    def _log_raw(self, topic: str, type_name: str, t: int, data: bytes, derived: bool = False) -> None:
        ch = self._channel(topic, type_name, derived)
        if ch is None:
            self.counts["unknown_type"] += 1
            return
        ch.log(data, log_time=max(0, t))
        self.counts["published"] += 1

    def channels(self) -> list[str]:
        """Topics advertised so far."""
        return sorted(self._channels)

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread.is_alive():
            self._thread.join(5.0)
        for ch in self._channels.values():
            ch.close()
