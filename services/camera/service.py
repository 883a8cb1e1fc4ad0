"""``pickbus camera --source 0|FILE|URL --calibration FILE``: a real camera on the bus.

Publishes ``pickbus/<cell>/robot/<arm>/camera/image`` (``CameraImage``) exactly as the sim does, so
perception consumes it unchanged: RGB8 (or JPEG / PNG), the calibration's intrinsics and distortion
in every message, ``extrinsics`` = the calibration's ``T_ee_camera`` (parent ``<arm>/tcp``, child
``<arm>/camera``), ``header.frame_id`` ``<arm>/camera``, ``header.stamp_ns`` = the exposure time on
the bus clock (the grab time less ``--latency-ms``). On a real cell the bus clock is wall time, the
clock the gateway stamps joint states with, so perception finds the joint state at the image time.

Phases (status ``phase``, each change logged ``from -> to (why)``): ``opening`` -> ``streaming`` ->
``lost`` (a device or stream stopped delivering: reopened every second, status FAULT with the reason)
-> ``ended`` (a file at its end without ``--loop``: the service exits 0) -> ``stopped``. Frames whose
size differs from the calibration's are not published (``size_mismatch``). Counters: ``frames``,
``size_mismatch``, ``source_errors``, ``reopens``, ``loops``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from pickbus.bus import keys
from pickbus.bus.lockstep import refuse_lockstep
from pickbus.bus.transforms import pose_from_matrix
from pickbus.errors import ConfigError
from pickbus.log import kv
from pickbus.service import ServiceRuntime
from pickbus.image_codec import ENCODINGS, encode_rgb
from pickbus.v1 import camera_pb2, common_pb2
from pickbus.world.config import load_world

from pickbus.calibration import Intrinsics, read_calibration
from .settings import CameraSettings
from .source import Grabbed, SourceError, VideoSource, source_kind

HELP = "Run a real camera (OpenCV VideoCapture: device, file or URL) as an arm's camera/image with its calibration."

__all__ = ["HELP", "add_arguments", "run", "CameraService", "image_message"]

E = camera_pb2.CameraImage


#: the settings this verb reads (``pickbus config``)
SETTINGS = CameraSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    CameraSettings.add_arguments(parser)


def image_message(g: Grabbed, cal: Intrinsics, T_ee_camera: np.ndarray, arm: str, encoding: str,
                  jpeg_quality: int = 90) -> E:
    """A ``CameraImage`` of frame ``g`` with the calibration (intrinsics, distortion, extrinsics)."""
    h, w = g.rgb.shape[:2]
    msg = E(width=w, height=h, encoding=ENCODINGS[encoding])
    msg.header.stamp_ns = g.stamp_ns
    try:
        _enc, msg.data, msg.step = encode_rgb(g.rgb, encoding, jpeg_quality)
    except ValueError:
        raise SourceError(f"frame {g.index} did not encode as {encoding}") from None
    msg.intrinsics.CopyFrom(camera_pb2.CameraIntrinsics(width=cal.width, height=cal.height, fx=cal.fx, fy=cal.fy,
                                                        cx=cal.cx, cy=cal.cy, distortion=list(cal.distortion)))
    msg.extrinsics.parent_frame_id = f"{arm}/tcp"
    msg.extrinsics.child_frame_id = f"{arm}/camera"
    msg.extrinsics.pose.CopyFrom(pose_from_matrix(T_ee_camera))
    return msg


class CameraService:
    """The grab -> stamp -> publish loop with its phases (see the module docstring)."""

    def __init__(self, rt: ServiceRuntime, args: CameraSettings, cal: Intrinsics,
                 T_ee_camera: np.ndarray) -> None:
        self.rt = rt
        self.args = args
        self.cal = cal
        self.T = T_ee_camera
        self.phase = "opening"
        self.reason = ""
        self.pub = rt.node.publisher(keys.CAMERA_IMAGE, E, arm=args.arm)
        self.frame_id = f"{args.arm}/camera"
        self.counters = rt.node.counters

    def _to(self, phase: str, why: str) -> None:
        if phase == self.phase and why == self.reason:
            return
        self.rt.log.info(f"{self.phase} -> {phase} ({why})", extra=kv(phase_from=self.phase, phase_to=phase, why=why))
        self.phase, self.reason = phase, why
        self.rt.node.publish_status_now()

    def status(self) -> common_pb2.ServiceStatus:
        S = common_pb2.ServiceStatus
        fault = self.reason if self.phase == "lost" or (self.phase == "opening" and self.reason) else ""
        msg = self.rt.node.status_message(state=S.FAULT if fault else S.RUNNING, phase=self.phase, last_error=fault)
        msg.state_reason = fault
        return msg

    def _open(self) -> VideoSource | None:
        a = self.args
        while not self.rt.stop.is_set():
            try:
                src = VideoSource(a.source or "", self.rt.node.clock.now_ns, fps=a.fps,
                                  latency_ns=int(round(a.latency_ms * 1e6)), width=self.cal.width,
                                  height=self.cal.height)
            except SourceError as e:
                self.counters.inc("source_errors")
                self._to("lost" if self.phase in ("streaming", "lost") else "opening", str(e))
                self.rt.stop.wait(1.0)
                continue
            self._to("streaming", f"{src.kind} {a.source} at {src.fps:g} fps")
            return src
        return None

    def run(self) -> None:
        a, clock = self.args, self.rt.node.clock
        while not self.rt.stop.is_set():
            src = self._open()
            if src is None:
                break
            t0 = clock.now()
            try:
                while not self.rt.stop.is_set():
                    if src.paced and not clock.sleep_until(t0 + src.index / src.fps, wall_timeout_s=1.0):
                        continue
                    g = src.read()
                    if g is None:  # the end of a file
                        if a.loop and src.rewind():
                            self.counters.inc("loops")
                            t0 = clock.now()
                            continue
                        self._to("ended", f"end of {a.source} after {src.index} frames")
                        return
                    self._publish(g)
            except SourceError as e:
                self.counters.inc("source_errors")
                self.counters.inc("reopens")
                self._to("lost", str(e))
                self.rt.stop.wait(1.0)
            finally:
                src.close()

    def _publish(self, g: Grabbed) -> None:
        h, w = g.rgb.shape[:2]
        if (w, h) != (self.cal.width, self.cal.height):
            self.counters.inc("size_mismatch")
            self.rt.node.ratelog.warning("camera:size", "frame size differs from the calibration: not published",
                                         width=w, height=h, calibrated=f"{self.cal.width}x{self.cal.height}")
            return
        self.pub.put(image_message(g, self.cal, self.T, self.args.arm, self.args.encoding, self.args.jpeg_quality),
                     frame_id=self.frame_id)
        self.counters.inc("frames")


def run(ns: argparse.Namespace) -> int:
    args = CameraSettings.from_args(ns)
    refuse_lockstep("pickbus camera")
    if not args.source:
        raise SystemExit("pickbus camera: --source is required (a device index, a video file or a URL)")
    if not args.calibration:
        raise SystemExit("pickbus camera: --calibration is required (intrinsics, distortion, size, T_ee_camera)")
    if source_kind(args.source) == "file" and not Path(args.source).is_file():
        raise SystemExit(f"pickbus camera: video file {args.source!r} does not exist")
    try:
        calib = read_calibration(args.calibration)
    except ConfigError as e:
        raise SystemExit(f"pickbus camera: {e}")
    if calib.intrinsics is None:
        raise SystemExit(f"pickbus camera: calibration {args.calibration} gives no intrinsics "
                         "(width, height, camera_matrix, or intrinsics: {...})")
    cal = calib.intrinsics
    T = calib.T_ee_camera
    if T is None:
        world = load_world(Path(args.world)) if args.world else load_world()
        T = world.T_ee_camera
    holder: list[CameraService] = []
    name = args.name or f"camera-{args.arm}"

    def status() -> common_pb2.ServiceStatus:
        if not holder:  # asked before the service exists
            return common_pb2.ServiceStatus(service=name, state=common_pb2.ServiceStatus.STARTING, phase="opening")
        return holder[0].status()

    with ServiceRuntime(f"camera-{args.arm}", args, status_fn=status) as rt:
        if calib.T_ee_camera is None:
            rt.log.warning("the calibration has no T_ee_camera: publishing the world's nominal mounting")
        svc = CameraService(rt, args, cal, np.asarray(T, float))
        holder.append(svc)
        rt.log.info("camera", extra=kv(arm=args.arm, source=args.source, kind=source_kind(args.source),
                                       size=f"{cal.width}x{cal.height}", distortion=len(cal.distortion),
                                       encoding=args.encoding))
        svc.run()
        svc._to("stopped", "asked to stop" if rt.stop.is_set() else svc.reason)
    return 0

