"""``pickbus perception``: blocks from one arm's eye-in-hand camera, and the turntable's motion.

:class:`PerceptionPipeline` (no bus code) turns one :class:`~pickbus.v1.camera_pb2.CameraImage`
into block estimates: validate and decode (:func:`.detector.decode_image`), look up ``q`` at the
image stamp (:class:`.state_buffer.JointStateBuffer`), ``T_base_camera = FK_tcp(q) @ T_ee_camera``,
detect tags (:class:`.detector.TagDetector`), fuse them into blocks (:class:`.blocks.BlockFuser`).
:class:`PerceptionService` runs it on the bus (keys: rows of :mod:`pickbus.bus.keys`), feeds
the :class:`.tracker.TurntableTracker`, publishes detections, tracks and a debug image, and answers
prediction queries. It never subscribes to ``sim/truth``.

Demand: clients say which frames they will look at (``detection_demand``: N frames in a time
window, :meth:`pickbus.client.Detections.collect`); perception keeps every requester's open demand
(a frame stamped inside a window counts towards it; a window lapses at its end) and tells the camera
(``camera_demand``) whether any is open and from when, so a sim with camera demand on renders only
frames someone will consume. The debug image is drawn only while someone subscribes to it.

Camera calibration comes from configuration: ``T_ee_camera`` from the world config (the sim's
nominal mounting) and the intrinsics from each image message, unless ``--calibration FILE``
(YAML: ``intrinsics: {width, height, fx, fy, cx, cy, distortion}`` and/or ``T_ee_camera: 4x4``)
gives a real camera's calibration.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
from foxglove_schemas_protobuf import CompressedImage_pb2

from pickbus import faults
from pickbus.bus import keys
from pickbus.bus.transforms import pose_from_matrix
from pickbus.errors import BusTimeout, ConfigError
from pickbus.geometry import FloatArray
from pickbus.log import kv
from pickbus.bus.demand import MAX_REQUESTER_CHARS, MAX_REQUESTERS
from pickbus.bus.deps import ROBOT
from pickbus.service import ServiceRuntime
from pickbus.kin.fk import fk_tcp
from pickbus.kin.panda import PandaModel
from pickbus.v1 import camera_pb2, common_pb2, perception_pb2, robot_pb2
from pickbus.world.config import WorldConfig, load_world

from .blocks import BlockEstimate, BlockFuser
from pickbus.calibration import Intrinsics, read_calibration

from .detector import ImageRejected, TagDetection, TagDetector, decode_image, image_bgr
from .settings import PerceptionSettings
from .state_buffer import JointStateBuffer
from .tracker import Prediction, TrackState, TurntableTracker

__all__ = [
    "HELP",
    "add_arguments",
    "run",
    "CameraCalibration",
    "FrameResult",
    "PerceptionPipeline",
    "PerceptionService",
    "detection_msg",
    "debug_image",
]

HELP = "Run the perception service: block poses from an arm's camera and the turntable's motion."

U8Array = npt.NDArray[np.uint8]

_log = logging.getLogger("pickbus.perception")

#: Fault point (``PICKBUS_FAULTS=perception.lossy_camera:N``: the next N camera frames): a lossy camera
#: link, 1 frame in 5 dropped and the others handled 100 ms late (the fault suite's camera fault).
LOSSY_CAMERA = faults.point("perception.lossy_camera", "the next frames: 1 in 5 dropped, the others 100 ms late")
_KIND = {"static": perception_pb2.STATIC, "dynamic": perception_pb2.DYNAMIC}


# ----------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class CameraCalibration:
    """Where the camera is on the hand and how it projects.

    T_ee_camera: 4x4 camera optical frame (OpenCV) in the hand TCP frame (m).
    intrinsics: a fixed calibration, or None to use each image's own intrinsics.
    expected_size: (width, height) px the camera must deliver, or None for any size.
    """

    T_ee_camera: FloatArray
    intrinsics: Intrinsics | None = None
    expected_size: tuple[int, int] | None = None

    @classmethod
    def from_world(cls, world: WorldConfig, *, check_size: bool = True) -> "CameraCalibration":
        """The sim's nominal mounting; intrinsics from the images; size = the configured camera."""
        size = (world.camera.width, world.camera.height) if check_size else None
        return cls(world.T_ee_camera, None, size)

    @classmethod
    def from_file(cls, path: Path, world: WorldConfig, *, check_size: bool = True) -> "CameraCalibration":
        """Read a calibration file (:func:`pickbus.calibration.read_calibration`: the pickbus format
        ``intrinsics`` and/or ``T_ee_camera``, or OpenCV's); what it does not give, from the world."""
        cal = read_calibration(path)
        T = world.T_ee_camera if cal.T_ee_camera is None else cal.T_ee_camera
        K = cal.intrinsics
        size = (world.camera.width, world.camera.height) if check_size else None
        if K is not None and check_size:
            size = (K.width, K.height)
        return cls(T, K, size)


# ----------------------------------------------------------------------------- pipeline


@dataclass
class FrameResult:
    """One processed image.

    stamp_ns: image stamp (bus clock); q: (7,) rad used (interpolated at the stamp);
    T_base_camera: 4x4 camera pose at the stamp (m); tags / blocks: what was seen;
    state_dt_s: distance from the stamp to the nearest joint sample when not interpolated (s);
    timings_ms: decode, detect, fuse.
    """

    stamp_ns: int
    seq: int
    q: FloatArray
    T_base_camera: FloatArray
    intrinsics: Intrinsics
    tags: list[TagDetection]
    blocks: list[BlockEstimate]
    interpolated: bool
    state_dt_s: float
    timings_ms: dict[str, float] = field(default_factory=dict)


class PerceptionPipeline:
    """Image -> block estimates for one team's arm (pure computation, thread-compatible).

    world: tag table, block geometry, turntable; team: whose base frame; calibration: camera.
    """

    def __init__(self, world: WorldConfig, team: str, calibration: CameraCalibration | None = None,
                 model: PandaModel | None = None) -> None:
        self.world = world
        self.team = team
        self.calibration = calibration or CameraCalibration.from_world(world)
        self.model = model or PandaModel.from_world(world)
        ids = frozenset(t for b in world.block_specs for t in b.tag_ids)
        self.detector = TagDetector(world.tags.edge, ids)
        self.fuser = BlockFuser(world, team)

    def camera_pose(self, q: npt.ArrayLike) -> FloatArray:
        """``T_base_camera`` (4x4, m) for joint angles ``q`` (7,) rad."""
        out: FloatArray = fk_tcp(np.asarray(q, dtype=float), self.model) @ self.calibration.T_ee_camera
        return out

    def decode(self, msg: camera_pb2.CameraImage) -> tuple[U8Array, Intrinsics]:
        """Validated grey image and intrinsics; raises :class:`ImageRejected`."""
        c = self.calibration
        return decode_image(msg, intrinsics=c.intrinsics, expected_size=c.expected_size)

    def process(self, msg: camera_pb2.CameraImage, states: JointStateBuffer) -> FrameResult:
        """Process one image message; raises :class:`ImageRejected` (image or joint-state reason)."""
        t0 = time.perf_counter()
        grey, K = self.decode(msg)
        stamp = int(msg.header.stamp_ns)
        look = states.at(stamp)
        if look.q is None:
            span = states.span_ns()
            where = "empty" if span is None else f"{span[0] * 1e-9:.3f}..{span[1] * 1e-9:.3f} s"
            raise ImageRejected(look.reason, f"no joint state at the image time {stamp * 1e-9:.3f} s "
                                             f"(buffer {where}, off by {look.dt_s:.3f} s)")
        t1 = time.perf_counter()
        res = self.process_grey(grey, K, look.q, stamp, int(msg.header.seq))
        res.interpolated, res.state_dt_s = look.interpolated, look.dt_s
        res.timings_ms["decode"] = (t1 - t0) * 1e3
        return res

    def process_grey(self, grey: U8Array, K: Intrinsics, q: npt.ArrayLike, stamp_ns: int = 0,
                     seq: int = 0) -> FrameResult:
        """Detect and fuse in a decoded grey image taken at joint angles ``q`` (rad)."""
        t0 = time.perf_counter()
        tags = self.detector.detect(grey, K)
        t1 = time.perf_counter()
        T_bc = self.camera_pose(q)
        blocks = self.fuser.fuse(tags, T_bc)
        t2 = time.perf_counter()
        return FrameResult(stamp_ns, seq, np.asarray(q, dtype=float), T_bc, K, tags, blocks, False, 0.0,
                           {"detect": (t1 - t0) * 1e3, "fuse": (t2 - t1) * 1e3})


def detection_msg(b: BlockEstimate, stamp_ns: int) -> perception_pb2.BlockDetection:
    """One block estimate as a BlockDetection (pose = T_base_block)."""
    return perception_pb2.BlockDetection(
        block_id=b.name, tag_ids=list(b.tag_ids), pose=pose_from_matrix(b.T_base_block),
        confidence=b.confidence, kind=_KIND[b.kind], up_face=b.up_face, image_stamp_ns=stamp_ns)


def detections_msg(res: FrameResult, team: str) -> perception_pb2.BlockDetections:
    """Every block of one frame; header stamp = the image stamp, frame = ``<team>/panda_link0``."""
    msg = perception_pb2.BlockDetections(image_seq=res.seq)
    msg.header.stamp_ns = res.stamp_ns
    msg.header.frame_id = f"{team}/panda_link0"
    msg.detections.extend(detection_msg(b, res.stamp_ns) for b in res.blocks)
    return msg


def prediction_msg(p: Prediction, time_ns: int) -> perception_pb2.BlockDetection:
    """A prediction as a BlockDetection (``image_stamp_ns`` = the predicted-for time)."""
    return perception_pb2.BlockDetection(
        block_id=p.name, pose=pose_from_matrix(p.T_base_block), covariance=p.covariance.reshape(-1).tolist(),
        confidence=p.confidence, kind=perception_pb2.DYNAMIC, up_face=p.up_face, image_stamp_ns=time_ns)


def track_msg(st: TrackState, blocks: list[tuple[float, BlockEstimate]], team: str) -> perception_pb2.TurntableTrack:
    """The tracker state; ``blocks`` = (image time s, newest fused pose) of each tracked block."""
    msg = perception_pb2.TurntableTrack(omega_rad_s=st.omega_rad_s, omega_std_rad_s=st.omega_std_rad_s,
                                        phase_rad=st.phase_rad)
    msg.header.stamp_ns = int(round(st.t_ref_s * 1e9))
    msg.header.frame_id = f"{team}/panda_link0"
    c = st.centre_base
    msg.centre_base.x, msg.centre_base.y, msg.centre_base.z = float(c[0]), float(c[1]), float(c[2])
    for t_s, b in blocks:
        msg.blocks.append(detection_msg(b, int(round(t_s * 1e9))))
    return msg


def debug_image(bgr: U8Array, res: FrameResult, *, edge: float, quality: int = 80) -> CompressedImage_pb2.CompressedImage:
    """Annotated JPEG (tags outlined with ids, block axes x red / y green / z blue, names and up faces)."""
    img = bgr.copy()
    K, D = res.intrinsics.K, res.intrinsics.D
    for t in res.tags:
        pts = np.round(t.corners_px).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(img, [pts], True, (0, 255, 0), 2)
        cv2.circle(img, tuple(int(v) for v in pts[0, 0]), 3, (0, 0, 255), -1)
        org = t.corners_px.mean(axis=0)
        cv2.putText(img, str(t.tag_id), (int(org[0]) - 10, int(org[1]) + 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 0, 255), 1, cv2.LINE_AA)
    T_cb = np.linalg.inv(res.T_base_camera)
    axis_len = edge * 0.75
    for b in res.blocks:
        T = T_cb @ b.T_base_block
        if T[2, 3] <= 0.01:
            continue
        pts = np.array([[0, 0, 0], [axis_len, 0, 0], [0, axis_len, 0], [0, 0, axis_len]], dtype=np.float64)
        cam = (T[:3, :3] @ pts.T).T + T[:3, 3]
        if np.any(cam[:, 2] <= 0.01):
            continue
        uv, _ = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), K, D)
        q = np.round(uv.reshape(-1, 2)).astype(int)
        o = (int(q[0, 0]), int(q[0, 1]))
        for k, colour in ((1, (0, 0, 255)), (2, (0, 255, 0)), (3, (255, 0, 0))):  # BGR: x red, y green, z blue
            cv2.line(img, o, (int(q[k, 0]), int(q[k, 1])), colour, 2, cv2.LINE_AA)
        label = f"{b.name} up {b.up_face} {b.kind[0]} {b.confidence:.2f}"
        cv2.putText(img, label, (o[0] + 8, o[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, label, (o[0] + 8, o[1] - 8), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1,
                    cv2.LINE_AA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    msg = CompressedImage_pb2.CompressedImage(format="jpeg", frame_id="camera")
    if ok:
        msg.data = buf.tobytes()
    msg.timestamp.FromNanoseconds(max(0, res.stamp_ns))
    return msg


# ----------------------------------------------------------------------------- bus service


#: the most frames one demand may ask for (a larger one is refused, counted ``demand_refused``)
MAX_DEMAND_FRAMES = 1000


class PerceptionService:
    """The bus side: subscriptions, the processing loop, publications and the predict queryable."""

    def __init__(self, rt: ServiceRuntime, world: WorldConfig, arm: str, calibration: CameraCalibration, *,
                 debug_rate_hz: float = 5.0, track_rate_hz: float = 10.0, state_wait_s: float = 0.2,
                 jpeg_quality: int = 80) -> None:
        self.rt = rt
        self.node = rt.node
        self.world = world
        self.arm = arm
        self.pipeline = PerceptionPipeline(world, arm, calibration)
        self.states = JointStateBuffer()
        c = self.pipeline.fuser.turntable_centre_base
        self.tracker = TurntableTracker(c, world.blocks.edge, radius=world.turntable.radius)
        self.debug_period_ns = int(1e9 / debug_rate_hz) if debug_rate_hz > 0 else 0
        self.track_period_ns = int(1e9 / track_rate_hz) if track_rate_hz > 0 else 0
        self.state_wait_s = state_wait_s
        self.jpeg_quality = jpeg_quality
        self._last_debug_ns = -(1 << 62)
        self._last_track_ns = -(1 << 62)
        self.last_error = ""
        self._recent_ok = True
        self._proc_ms = 0.0
        n = self.node
        self.pub_det = n.publisher(keys.DETECTIONS, perception_pb2.BlockDetections, arm=arm)
        self.pub_track = n.publisher(keys.TURNTABLE, perception_pb2.TurntableTrack, arm=arm)
        self.pub_debug = n.publisher(keys.DEBUG_IMAGE, CompressedImage_pb2.CompressedImage, arm=arm,
                                     drop_when_congested=True)
        self.sub_state = n.subscribe(keys.JOINT_STATE, robot_pb2.JointState, self._on_state, arm=arm)
        self.sub_image = n.subscribe(keys.CAMERA_IMAGE, camera_pb2.CameraImage, queue_size=2, arm=arm)
        self.q_predict = n.queryable(keys.PREDICT, perception_pb2.PredictRequest,
                                     perception_pb2.PredictResponse, self._on_predict, arm=arm)
        #: open demands: requester -> [frames still wanted, after_ns, until_ns]
        self._demands: dict[str, list[int]] = {}
        self._demand_new = False
        self._camera_said: tuple[bool, int] | None = None
        self.pub_cam_demand = n.publisher(keys.CAMERA_DEMAND, camera_pb2.CameraDemand, arm=arm)
        self.sub_demand = n.subscribe(keys.DETECTION_DEMAND, perception_pb2.DetectionDemand, self._on_demand,
                                      arm=arm)

    # -- inputs

    def _on_state(self, msg: robot_pb2.JointState) -> None:
        if not self.states.add(msg.header.stamp_ns, msg.position):
            self.node.counters.inc("joint_state_dropped")

    def _on_demand(self, msg: perception_pb2.DetectionDemand) -> None:
        """Keep a requester's newest demand (refused and counted ``demand_refused`` when malformed)."""
        who, after, until = msg.requester, int(msg.after_ns), int(msg.until_ns)
        bad = ("no requester" if not who or len(who) > MAX_REQUESTER_CHARS else
               f"frames {msg.frames} above {MAX_DEMAND_FRAMES}" if msg.frames > MAX_DEMAND_FRAMES else
               "until_ns not after after_ns" if msg.frames and until <= after else
               f"more than {MAX_REQUESTERS} requesters" if who not in self._demands and
               len(self._demands) >= MAX_REQUESTERS else "")
        if bad:
            self.node.counters.inc("demand_refused")
            self.node.ratelog.warning("demand", "demand refused", reason=bad, requester=who[:MAX_REQUESTER_CHARS])
            return
        with self.node.clock.cond:
            if msg.frames:
                self._demands[who] = [int(msg.frames), after, until]
            else:
                self._demands.pop(who, None)
            self._demand_new = True
        self.node.counters.inc("demands")

    def _count_frame(self, stamp_ns: int) -> None:
        """A processed frame counts towards every open demand whose window holds its stamp."""
        with self.node.clock.cond:
            for d in self._demands.values():
                if d[1] <= stamp_ns <= d[2]:
                    d[0] -= 1

    def refresh_demand(self) -> None:
        """Drop satisfied and lapsed demands; tell the camera when whether frames are wanted (or
        from when) changed."""
        now = self.node.clock.now_ns()
        with self.node.clock.cond:
            for who in [w for w, d in self._demands.items() if d[0] <= 0 or d[2] < now]:
                del self._demands[who]
            self._demand_new = False
            want = (bool(self._demands), min((d[1] for d in self._demands.values()), default=0))
        if want == self._camera_said:
            return
        self._camera_said = want
        msg = camera_pb2.CameraDemand(requester=self.node.service, active=want[0], from_ns=want[1])
        msg.header.stamp_ns = max(1, now)
        self.pub_cam_demand.put(msg)

    def _reject(self, exc: ImageRejected, stamp_ns: int) -> None:
        c = self.node.counters
        c.inc("rejected")
        c.inc(f"rejected_{exc.code}")
        self.last_error = str(exc)
        self._recent_ok = False
        self.node.ratelog.warning(f"reject:{exc.code}", "image rejected", reason=exc.code, error=exc.message,
                                  stamp_ns=stamp_ns)

    def handle_image(self, msg: camera_pb2.CameraImage) -> FrameResult | None:
        """Process one image end to end (publishing everything); None if it was rejected."""
        c = self.node.counters
        c.inc("images")
        stamp = int(msg.header.stamp_ns)
        span = self.states.span_ns()
        # under lockstep no later state can come while this holds the clock: the sim sends a frame's
        # own joint state with it (at the same tick), so there is nothing to wait for
        if span is not None and span[1] < stamp and self.state_wait_s > 0 and not self.node.clock.lockstep:
            self.states.wait_for(stamp, self.state_wait_s)
        t0 = time.perf_counter()
        try:
            res = self.pipeline.process(msg, self.states)
        except ImageRejected as exc:
            self._reject(exc, stamp)
            return None
        c.inc("processed")
        self._count_frame(stamp)
        c.inc("state_interpolated" if res.interpolated else ("state_exact" if res.state_dt_s == 0 else "state_held"))
        c.inc("tags", len(res.tags))
        c.inc("blocks", len(res.blocks))
        self._recent_ok = True
        self.pub_det.put(detections_msg(res, self.arm))
        t_s = stamp * 1e-9
        if self.tracker.add(t_s, res.blocks):
            c.inc("tracker_observations")
        if self.track_period_ns and stamp - self._last_track_ns >= self.track_period_ns:
            st = self.tracker.state()
            if st.ok:
                self._last_track_ns = stamp
                self.pub_track.put(track_msg(st, self.tracker.tracked(), self.arm))
                c.inc("tracks")
        if (self.debug_period_ns and stamp - self._last_debug_ns >= self.debug_period_ns
                and self.pub_debug.has_subscribers()):
            self._last_debug_ns = stamp
            bgr = image_bgr(msg)
            if bgr is not None:
                self.pub_debug.put(debug_image(bgr, res, edge=self.world.blocks.edge, quality=self.jpeg_quality))
                c.inc("debug_images")
        self._proc_ms = 0.9 * self._proc_ms + 0.1 * (time.perf_counter() - t0) * 1e3 if self._proc_ms else \
            (time.perf_counter() - t0) * 1e3
        return res

    def _on_predict(self, req: perception_pb2.PredictRequest) -> perception_pb2.PredictResponse:
        c = self.node.counters
        try:
            block_id = self._block_id(req.block_id)
        except ConfigError as exc:
            c.inc("predict_refused")
            return perception_pb2.PredictResponse(ok=False, message=str(exc))
        t_ns = int(req.time_ns) or self.node.clock.now_ns()
        p = self.tracker.predict(block_id, t_ns * 1e-9)
        if not p.ok:
            c.inc("predict_refused")
            return perception_pb2.PredictResponse(ok=False, message=p.reason)
        c.inc("predictions")
        return perception_pb2.PredictResponse(ok=True, message=f"horizon {p.horizon_s:.2f} s, last seen "
                                                                f"{p.age_s:.2f} s ago", block=prediction_msg(p, t_ns))

    def _block_id(self, text: str) -> int:
        names = {b.name: b.block_id for b in self.world.block_specs}
        if text in names:
            return names[text]
        if text.strip().isdigit():
            self.world.block(int(text))  # raises ConfigError if out of range
            return int(text)
        raise ConfigError(f"unknown block {text!r}; valid: a name like {next(iter(names))!r} .. or an id "
                          f"0..{len(names) - 1}")

    # -- status / loop

    def status(self) -> common_pb2.ServiceStatus:
        """ServiceStatus: RUNNING, or DEGRADED after a rejection / with no joint state."""
        st = self.tracker.state()
        degraded = not self._recent_ok or len(self.states) == 0
        phase = "tracking" if st.ok else ("running" if self.node.counters.get("processed") else "waiting_for_images")
        d, f, b = self.pipeline.detector, self.pipeline.fuser, self.states
        extra = [("proc_us_avg", int(self._proc_ms * 1000)), ("tags_unknown_id", d.unknown_ids),
                 ("tags_too_small", d.small_tags), ("tags_too_oblique", d.oblique_tags),
                 ("tags_clipped", d.border_tags), ("fusion_conflicts", f.conflicts),
                 ("tracker_ignored", self.tracker.ignored), ("joint_state_out_of_order", b.out_of_order),
                 ("joint_state_resets", b.resets), ("joint_state_bad", b.bad_samples)]
        return self.node.status_message(
            state=common_pb2.ServiceStatus.DEGRADED if degraded else common_pb2.ServiceStatus.RUNNING,
            phase=phase, last_error=self.last_error, extra=extra)

    _lossy = 0

    def loop(self) -> None:
        """Process images until the runtime is asked to stop."""
        clock, img = self.node.clock, self.sub_image
        # lockstep: bus time only, and 1 s (a wake-up is a barrier; a demand or an image wakes it at once,
        # the timeout only lets a window that lapsed without frames go)
        bus_s, wall_s = (1.0, None) if clock.lockstep else (None, 0.2)
        while not self.rt.stop.is_set():
            self.refresh_demand()
            clock.wait(lambda: bool(img.pending) or self._demand_new or self.rt.stop.is_set(),
                       on=(img.key, self.sub_demand.key), timeout_s=bus_s, wall_timeout_s=wall_s)
            if not img.pending:
                continue
            try:
                msg = img.recv(timeout_s=0.0)
            except BusTimeout:
                continue
            if LOSSY_CAMERA.fire():  # a lossy camera link (the fault suite): 1 frame in 5 lost, the rest 100 ms late
                self._lossy += 1
                if self._lossy % 5 == 0:
                    self.node.counters.inc("fault_frames_dropped")
                    continue
                self.node.clock.sleep(0.1)
                self.node.counters.inc("fault_frames_delayed")
            try:
                self.handle_image(msg)
            except Exception as exc:  # a bug must not take the service down: count, log, go on
                self.node.counters.inc("internal_error")
                self.last_error = f"internal: {exc!r}"
                _log.exception("image processing failed", extra=kv(error=repr(exc)))


#: the settings this verb reads (``pickbus config``)
SETTINGS = PerceptionSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    PerceptionSettings.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    cfg = PerceptionSettings.from_args(args)
    world = load_world(Path(cfg.world)) if cfg.world else load_world()
    check = not cfg.any_size
    calib = (CameraCalibration.from_file(Path(cfg.calibration), world, check_size=check) if cfg.calibration
             else CameraCalibration.from_world(world, check_size=check))
    holder: dict[str, Any] = {}

    def status() -> common_pb2.ServiceStatus:
        svc, rt = holder.get("svc"), holder.get("rt")
        if svc is not None:
            st: common_pb2.ServiceStatus = svc.status()
            return st
        if rt is None:  # the runtime's first status, published while it is still being made
            return common_pb2.ServiceStatus(service=f"perception-{cfg.arm}", state=common_pb2.ServiceStatus.STARTING,
                                            phase="starting")
        msg: common_pb2.ServiceStatus = rt.node.status_message(state=common_pb2.ServiceStatus.STARTING,
                                                               phase="starting")
        return msg

    # instance name: --name or PICKBUS_NAME (the launcher's), else perception-<arm>
    with ServiceRuntime(f"perception-{cfg.arm}", cfg, status_fn=status, needs=[ROBOT]) as rt:
        holder["rt"] = rt
        svc = PerceptionService(rt, world, cfg.arm, calib, debug_rate_hz=cfg.debug_rate,
                                track_rate_hz=cfg.track_rate, state_wait_s=cfg.state_wait,
                                jpeg_quality=cfg.jpeg_quality)
        holder["svc"] = svc
        rt.log.info("perception running", extra=kv(
            arm=cfg.arm, intrinsics="calibration" if calib.intrinsics else "image",
            expected_size=list(calib.expected_size) if calib.expected_size else None,
            detections=svc.pub_det.key, turntable=svc.pub_track.key, predict=svc.q_predict.key,
            debug_image=svc.pub_debug.key))
        worker = rt.node.spawn("perception-loop", svc.loop)  # a lockstep participant's logic thread
        rt.wait()
        worker.join(timeout=2.0)
    return 0


if __name__ == "__main__":
    import sys

    _p = argparse.ArgumentParser(prog="pickbus perception", description=HELP)
    add_arguments(_p)
    sys.exit(run(_p.parse_args()))
