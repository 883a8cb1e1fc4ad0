"""``pickbus bench perception [--json]``: perception scored against sim truth (in process, no bus).

Detection: for each seed, the arm is driven (IK, then the sim's servos settle) to the viewpoints a
strategy uses: the spotting pose above its static platform, hover poses above each static block
(the TCP 15 cm above the block centre as in the report, and the camera centred 10 cm above it),
and views of the near side of the turntable. Each rendered 800x448 image is processed by the same
:class:`~services.perception.service.PerceptionPipeline` as the service, with ``q`` read
from the simulated arm. Truth decides which blocks count as "in view": the tag on the block's true
up face projects fully inside the image, faces the camera, and is unoccluded (a segmentation
render: >= 95 % of its sample points show the block).

Figures: ``recall`` (detected / in view), position error (median, p95; hover views and all views),
yaw error modulo 90 deg, top-face and static/dynamic correctness, ``fps`` of the pipeline (decode +
joint lookup + detect + fuse of RGB8 messages, single thread), and the turntable tracker's angular
velocity error after 1, 3, 10 s at 0.03, 0.0523, 0.08 rad/s with its 2 s-ahead prediction error.
Human lines first; with ``--json`` one JSON object is the last line of stdout.

``--realism typical|harsh``: every rendered frame goes through the sim bridge's camera effects
(:mod:`bridge.sim.realism`: noise, motion blur, light level, lens distortion, JPEG) and
perception gets the published intrinsics with the distortion, as from ``pickbus sim --realism``; the
world varies too (block friction and mass, turntable drift). The JSON gains ``realism``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from dataclasses import dataclass, field
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from bridge.sim.realism.sim import SimRealism  # noqa: E402
from pickbus.geometry import FloatArray, grasp_yaw, up_face, yaw_error_mod90  # noqa: E402
from services.perception.detector import Intrinsics  # noqa: E402
from services.perception.service import PerceptionPipeline  # noqa: E402
from services.perception.state_buffer import JointStateBuffer  # noqa: E402
from services.perception.tracker import TurntableTracker  # noqa: E402
from pickbus.testing.sim_rig import SimRig, View, grey as to_grey  # noqa: E402
from pickbus.image_codec import jpeg_bytes  # noqa: E402
from pickbus.v1 import camera_pb2  # noqa: E402
from pickbus.world.config import WorldConfig, load_world  # noqa: E402

HELP = "Perception vs sim truth: recall, position/yaw error, top face, fps, turntable omega and prediction."

__all__ = ["HELP", "add_arguments", "run"]


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _ints(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        if "-" in part.strip()[1:]:
            a, b = part.split("-", 1)
            out += list(range(int(a), int(b) + 1))
        elif part.strip():
            out.append(int(part))
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=_ints, default=_ints("0-9"), help="world seeds, e.g. 0-9 or 1,5 (default 0-9)")
    parser.add_argument("--team", default="blue", choices=("red", "blue"), help="whose arm and camera")
    parser.add_argument("--speeds", type=_floats, default=_floats("0.03,0.0523,0.08"),
                        help="turntable speeds to track, rad/s (default 0.03,0.0523,0.08)")
    parser.add_argument("--track-seconds", type=float, default=10.0, help="tracking duration per speed, s sim")
    parser.add_argument("--track-rate", type=float, default=10.0, help="camera rate while tracking, Hz sim")
    parser.add_argument("--track-seed", type=int, default=3, help="world seed of the tracking runs")
    parser.add_argument("--fps-frames", type=int, default=300, help="frames timed for the processing rate")
    parser.add_argument("--perturb", action="store_true",
                        help="apply the hidden perturbation (camera mounting off by up to 1 cm / 2 deg, ...): "
                             "scores what an uncalibrated camera costs")
    parser.add_argument("--realism", default="off", choices=("off", "typical", "harsh"),
                        help="the sim bridge's camera effects on every frame, the distortion in the intrinsics "
                             "(default %(default)s)")
    parser.add_argument("--jpeg-quality", type=int, default=0,
                        help="without realism: perception gets every frame as JPEG of this quality (1-100; 0: raw)")
    parser.add_argument("--save-images", default=None, help="folder to write the rendered views (PNG) into")
    parser.add_argument("--json", action="store_true", help="print one JSON object as the last stdout line")


# ----------------------------------------------------------------------------- helpers


def _pct(a: list[float], q: float) -> float:
    return float(np.percentile(a, q)) if a else math.nan


def _r(x: float, n: int = 3) -> float | None:
    return None if not math.isfinite(x) else round(float(x), n)


@dataclass
class _Scores:
    views: int = 0
    skipped: int = 0
    visible: dict[str, int] = field(default_factory=lambda: {"spot": 0, "hover": 0, "turntable": 0})
    found: dict[str, int] = field(default_factory=lambda: {"spot": 0, "hover": 0, "turntable": 0})
    pos: dict[str, list[float]] = field(default_factory=lambda: {"spot": [], "hover": [], "turntable": []})
    yaw: dict[str, list[float]] = field(default_factory=lambda: {"spot": [], "hover": [], "turntable": []})
    up_ok: int = 0
    kind_ok: int = 0
    detections: int = 0
    gross: int = 0
    missed: list[str] = field(default_factory=list)
    gross_list: list[str] = field(default_factory=list)


class _Webcam:
    """What perception receives from the rig's camera at a realism level (the sim bridge's effects,
    JPEG decoded as perception decodes it; the published intrinsics with the lens distortion)."""

    def __init__(self, rig: SimRig, level: str, seed: int, jpeg_quality: int = 0) -> None:
        self.team = rig.team
        #: realism off: 1-100 sends the frames as JPEG of that quality (a stream that fits a slow
        #: link), decoded as perception decodes it; 0: raw
        self.jpeg_quality = int(jpeg_quality)
        self.realism = SimRealism(rig.cell, rig.world, seed, level, (rig.team,))
        cam = self.realism.camera(rig.team)
        k = rig.K
        self.K = k if cam is None else Intrinsics(k.width, k.height, k.fx, k.fy, k.cx, k.cy, cam.distortion)

    def grey(self, rgb: np.ndarray) -> np.ndarray:
        cam = self.realism.camera(self.team)
        if cam is not None:
            jpeg = cam.encode(self.realism.expose(self.team, rgb))
        elif self.jpeg_quality > 0:
            jpeg = jpeg_bytes(rgb, self.jpeg_quality)
        else:
            return to_grey(rgb)
        return np.asarray(cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE), np.uint8)


def _viewpoints(rig: SimRig) -> list[tuple[str, str, FloatArray]]:
    """(category, label, T_base_tcp) for one seed; hover targets come from the truth of the blocks."""
    w, team = rig.world, rig.team
    out: list[tuple[str, str, FloatArray]] = []
    sp = w.world_to_base(team, [*w.teams[team].static_platform_xy, w.platform.top_z])
    top = w.platform.top_z + w.blocks.edge / 2
    out.append(("spot", "spot", rig.tcp_pose(sp[0], sp[1], top + 0.30, 0.0, True)))
    truth = rig.truth_base()
    for spec in w.block_specs:
        if spec.kind != "static" or spec.team != team:
            continue
        T = truth[spec.block_id]
        x, y, z = T[:3, 3]
        yaw = grasp_yaw(T)
        out.append(("hover", f"{spec.name}@tcp0.15", rig.tcp_pose(x, y, z + 0.15, yaw, False)))
        out.append(("hover", f"{spec.name}@cam0.10", rig.tcp_pose(x, y, z + 0.10, yaw, True)))
    c = w.world_to_base(team, [*w.turntable.centre_xy, w.turntable.top_z])
    toward = -1.0 if c[1] < 0 else 1.0  # the disk's near side is toward the robot base
    near_y = c[1] - toward * 0.24
    yaw_tt = -math.pi / 2 if toward < 0 else math.pi / 2
    for dx, h in ((0.0, 0.25), (-0.10, 0.22), (0.10, 0.22)):
        out.append(("turntable", f"turntable dx={dx:+.2f}", rig.tcp_pose(c[0] + dx, near_y, top + h, yaw_tt, True)))
    return out


def _score_view(v: View, pipe: PerceptionPipeline, sc: _Scores, verbose: list[str], cam: _Webcam | None = None) -> None:
    grey = v.grey if cam is None else cam.grey(v.rgb)
    res = pipe.process_grey(grey, v.K if cam is None else cam.K, v.q, v.stamp_ns)
    found = {b.block_id: b for b in res.blocks}
    sc.views += 1
    for bid in sorted(v.visible):
        sc.visible[v.category] += 1
        if bid in found:
            sc.found[v.category] += 1
            b, T = found[bid], v.truth_base[bid]
            sc.pos[v.category].append(float(np.linalg.norm(b.position - T[:3, 3])) * 1e3)
            sc.yaw[v.category].append(math.degrees(yaw_error_mod90(b.T_base_block, T)))
        else:
            sc.missed.append(f"{v.label}:{pipe.world.block(bid).name}")
    for bid, b in found.items():
        T = v.truth_base[bid]
        sc.detections += 1
        sc.up_ok += int(b.up_face == up_face(T))
        kind = pipe.world.block(bid).kind
        sc.kind_ok += int(b.kind == kind)
        err = float(np.linalg.norm(b.position - T[:3, 3]))
        if err > 0.02:
            sc.gross += 1
            sc.gross_list.append(f"{v.label}:{b.name}:{err * 1e3:.0f}mm")
    verbose.append(f"  {v.label:28s} visible {len(v.visible)} found {len(set(found) & v.visible)} "
                   f"(+{len(set(found) - v.visible)} partial) tags {len(res.tags)}")


def _fps(views: list[View], pipe: PerceptionPipeline, n: int) -> dict[str, float]:
    """Single-thread rate of the whole per-image pipeline on RGB8 messages."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        msgs = []
        states = JointStateBuffer()
        for i, v in enumerate(views):
            m = camera_pb2.CameraImage(width=v.K.width, height=v.K.height, step=v.K.width * 3,
                                       encoding=camera_pb2.CameraImage.RGB8, data=v.rgb.tobytes())
            m.header.stamp_ns = 1_000_000 * (i + 1)
            m.intrinsics.CopyFrom(camera_pb2.CameraIntrinsics(width=v.K.width, height=v.K.height, fx=v.K.fx,
                                                              fy=v.K.fy, cx=v.K.cx, cy=v.K.cy))
            states.add(m.header.stamp_ns, v.q)
            msgs.append(m)
        if not msgs:
            return {"fps": math.nan}
        per: list[float] = []
        for i in range(n):
            m = msgs[i % len(msgs)]
            t0 = time.perf_counter()
            pipe.process(m, states)
            per.append(time.perf_counter() - t0)
        total = float(sum(per))
        return {"fps": n / total, "frame_ms_median": _pct(per, 50) * 1e3, "frame_ms_p95": _pct(per, 95) * 1e3}
    finally:
        cv2.setNumThreads(threads)


def _tracking(world0: WorldConfig, team: str, speed: float, seed: int, seconds: float, rate: float,
              log: list[str], perturb: bool = False, realism: str = "off", jpeg_quality: int = 0) -> dict[str, Any]:
    del world0  # the tracking worlds differ from the detection world only in the turntable speed
    world = load_world(overrides={"turntable": {"speed": speed}})
    rig = SimRig(world, seed, team, perturb)
    cam = _Webcam(rig, realism, seed, jpeg_quality)
    try:
        pipe = PerceptionPipeline(world, team)
        c = pipe.fuser.turntable_centre_base
        toward = -1.0 if c[1] < 0 else 1.0
        top = world.turntable.top_z + world.blocks.edge / 2
        T = rig.tcp_pose(c[0], c[1] - toward * 0.24, top + 0.25, -math.pi / 2 if toward < 0 else math.pi / 2, True)
        if not rig.move(T):
            return {"speed": speed, "error": "no IK for the turntable view"}
        tr = TurntableTracker(c, world.blocks.edge, radius=world.turntable.radius)
        cell = rig.cell
        nstep = max(1, int(round(1.0 / (rate * cell.timestep))))
        t0 = cell.time
        marks = [m for m in (1.0, 3.0, 10.0) if m <= seconds + 1e-9]
        errs: dict[str, float | None] = {}
        while True:
            el = cell.time - t0
            grey = cam.grey(cell.render_camera(team))
            res = pipe.process_grey(grey, cam.K, rig.arm.q(), int(round(cell.time * 1e9)))
            tr.add(cell.time, res.blocks)
            while marks and el >= marks[0] - 1e-6:
                st = tr.state()
                true = cell.turntable_speed()
                errs[f"{marks[0]:g}"] = abs(st.omega_rad_s - true) / abs(true) * 100 if st.ok else None
                marks.pop(0)
            if el >= seconds - 1e-6:
                break
            cam.realism.step()
            cell.step(nstep)
        st = tr.state()
        true = cell.turntable_speed()
        t_now = cell.time
        ids = [b.block_id for _, b in tr.tracked()]
        preds = {b: tr.predict(b, t_now + 2.0) for b in ids}
        cell.step(int(round(2.0 / cell.timestep)))
        truth = rig.truth_base()
        perr = [float(np.linalg.norm(p.T_base_block[:3, 3] - truth[b][:3, 3])) * 1e3 for b, p in preds.items() if p.ok]
        out = {"speed": speed, "omega_true": true, "omega_est": st.omega_rad_s, "omega_std": st.omega_std_rad_s,
               "omega_err_pct": errs, "pred_err_2s_mm_max": max(perr) if perr else None,
               "pred_err_2s_mm_median": _pct(perr, 50) if perr else None, "blocks_tracked": len(ids),
               "centre_err_mm": float(np.linalg.norm((st.centre_base - c)[:2])) * 1e3}
        log.append(f"  speed {speed:.4f} rad/s: omega err 1/3/10 s = "
                   + " / ".join("-" if errs.get(k) is None else f"{errs[k]:.2f}%" for k in ("1", "3", "10"))
                   + f"; 2 s prediction error max {out['pred_err_2s_mm_max'] or math.nan:.2f} mm over {len(ids)} blocks")
        return out
    finally:
        rig.close()


def run(args: argparse.Namespace) -> int:
    wall0 = time.monotonic()
    world = load_world()
    team = args.team
    pipe = PerceptionPipeline(world, team)
    sc = _Scores()
    views_all: list[View] = []
    lines: list[str] = []
    print(f"perception bench: seeds {args.seeds}, team {team}, realism {args.realism}", flush=True)
    for seed in args.seeds:
        rig = SimRig(world, seed, team, args.perturb)
        cam = _Webcam(rig, args.realism, seed, args.jpeg_quality)
        try:
            lines.clear()
            for category, label, T in _viewpoints(rig):
                if not rig.move(T):
                    sc.skipped += 1
                    lines.append(f"  {label:28s} skipped (no IK)")
                    continue
                v = rig.capture(category, f"s{seed} {label}")
                views_all.append(v)
                _score_view(v, pipe, sc, lines, cam)
                if args.save_images:
                    os.makedirs(args.save_images, exist_ok=True)
                    name = f"seed{seed}_{label.replace(' ', '_').replace('@', '_')}.png"
                    cv2.imwrite(os.path.join(args.save_images, name), cv2.cvtColor(v.rgb, cv2.COLOR_RGB2BGR))
        finally:
            rig.close()
        print(f"seed {seed}:", flush=True)
        for ln in lines:
            print(ln)
    fps = _fps(views_all, pipe, args.fps_frames)
    track_lines: list[str] = []
    tracks = [_tracking(world, team, s, args.track_seed, args.track_seconds, args.track_rate, track_lines,
                        args.perturb, args.realism, args.jpeg_quality)
              for s in args.speeds]

    vis = sum(sc.visible.values())
    fnd = sum(sc.found.values())
    pos_all = [e for v in sc.pos.values() for e in v]
    yaw_all = [e for v in sc.yaw.values() for e in v]

    def worst(key: str) -> float | None:
        vals = [t["omega_err_pct"].get(key) for t in tracks if "omega_err_pct" in t]
        if not vals or any(v is None for v in vals):
            return None
        return max(float(v) for v in vals if v is not None)

    pred_max = [t["pred_err_2s_mm_max"] for t in tracks if t.get("pred_err_2s_mm_max") is not None]
    result: dict[str, Any] = {
        "bench": "perception",
        "seeds": args.seeds,
        "team": team,
        "perturb": bool(args.perturb),
        "realism": args.realism,
        "jpeg_quality": args.jpeg_quality,
        "views": sc.views,
        "views_skipped": sc.skipped,
        "blocks_in_view": vis,
        "recall": _r(fnd / vis if vis else math.nan, 4),
        "recall_by_view": {k: _r(sc.found[k] / sc.visible[k], 4) if sc.visible[k] else None for k in sc.visible},
        "pos_err_median_mm": _r(_pct(sc.pos["hover"], 50)),
        "pos_err_p95_mm": _r(_pct(sc.pos["hover"], 95)),
        "pos_err_all_median_mm": _r(_pct(pos_all, 50)),
        "pos_err_all_p95_mm": _r(_pct(pos_all, 95)),
        "pos_err_by_view_median_mm": {k: _r(_pct(v, 50)) for k, v in sc.pos.items()},
        "yaw_err_median_deg": _r(_pct(yaw_all, 50)),
        "yaw_err_p95_deg": _r(_pct(yaw_all, 95)),
        "yaw_err_hover_median_deg": _r(_pct(sc.yaw["hover"], 50)),
        "top_face_correct": _r(sc.up_ok / sc.detections if sc.detections else math.nan, 4),
        "kind_correct": _r(sc.kind_ok / sc.detections if sc.detections else math.nan, 4),
        "detections": sc.detections,
        "gross_errors": sc.gross,
        "missed": sc.missed,
        "gross": sc.gross_list,
        "fps": _r(fps.get("fps", math.nan), 1),
        "frame_ms_median": _r(fps.get("frame_ms_median", math.nan)),
        "frame_ms_p95": _r(fps.get("frame_ms_p95", math.nan)),
        "omega_err_1s_pct": _r(worst("1") or math.nan),
        "omega_err_3s_pct": _r(worst("3") or math.nan),
        "omega_err_10s_pct": _r(worst("10") or math.nan),
        "pred_err_2s_mm": _r(max(pred_max) if pred_max else math.nan),
        "tracking": tracks,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(), "python": platform.python_version(),
                    "opencv": cv2.__version__, "mujoco": mujoco.__version__, "fps_threads": 1},
        "wall_s": round(time.monotonic() - wall0, 1),
    }
    print("tracking:")
    for ln in track_lines:
        print(ln)
    print(f"recall {result['recall']} ({fnd}/{vis} blocks with the top face in view, {sc.views} views, "
          f"{sc.skipped} skipped); by view {result['recall_by_view']}")
    print(f"position error hover median {result['pos_err_median_mm']} mm, p95 {result['pos_err_p95_mm']} mm; "
          f"all views median {result['pos_err_all_median_mm']} mm, p95 {result['pos_err_all_p95_mm']} mm")
    print(f"yaw error (mod 90) median {result['yaw_err_median_deg']} deg, p95 {result['yaw_err_p95_deg']} deg; "
          f"top face correct {result['top_face_correct']}, static/dynamic correct {result['kind_correct']}, "
          f"gross errors {sc.gross}")
    print(f"processing {result['fps']} fps single thread (median {result['frame_ms_median']} ms per 800x448 frame)")
    print(f"omega error worst over speeds: 1 s {result['omega_err_1s_pct']}%, 3 s {result['omega_err_3s_pct']}%, "
          f"10 s {result['omega_err_10s_pct']}%; 2 s prediction error max {result['pred_err_2s_mm']} mm")
    print(f"wall {result['wall_s']} s")
    if sc.missed:
        print(f"missed: {', '.join(sc.missed)}")
    if sc.gross_list:
        print(f"gross errors (> 20 mm): {', '.join(sc.gross_list)}")
    if args.json:
        print(json.dumps(result, default=float), flush=True)
    return 0


if __name__ == "__main__":
    _p = argparse.ArgumentParser(prog="pickbus bench perception", description=HELP)
    add_arguments(_p)
    sys.exit(run(_p.parse_args()))
