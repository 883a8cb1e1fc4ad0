"""``pickbus bench ik``: IK solvers on a seeded set of challenge grasp and stacking poses.

The set (base frame of each team's robot, both teams, TCP pointing down):

* ``static``: blocks on the static platform (centre (0.562, +-0.169) +- 0.1 m), block-centre
  z = 0.225 and hover/lift z = 0.325 / 0.375; yaw wrapped by report eq. (8).
* ``goal``: the goal platform, placing a block on a stack of 0..11 (so 1..12 blocks, edge 0.0508,
  top z = 0.2) and hovering 0.10 m above it; yaw wrapped by eq. (8).
* ``turntable``: the reachable arc of challenge.md around the point nearest the robot (radius
  0.21-0.27 m, half-arc 20/30/35 deg at 0.21/0.24/0.27 m, linear between), grasp z = 0.225 and
  hover z = 0.325, yaw uniform in [0, 2 pi).

Each pose has the seed a strategy would use: the neutral pose or a fixed hover pose of its region.
Poses are generated inside the geometric reach only (no solver decides what is "reachable"):
besides challenge.md's arc, a top-down pose is kept only if its wrist centre *can* be at a
distance from the shoulder that the elbow allows (joint limits ignored; see
:func:`top_down_reach_ok`). High stack poses that fail this are counted and reported
separately (``beyond_reach``), with the codes the solvers return for them.

Success = the solver says ok, and an independent check agrees: FK residual <= 1e-4 m and
1e-3 rad (the course's tolerances) and every joint inside its limits. Timing: the solvers take
turns on chunks of ``--chunk`` consecutive poses (ABBA order): within a chunk a solver runs call
after call, as in a service, and drifts of the machine's load hit every solver alike. Medians
and p99 pool all ``--reps`` passes (``median_ms_per_pass`` shows each).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from typing import Any, NamedTuple

import numpy as np

from pickbus.geometry import wrap_grasp_yaw
from pickbus.kin.fk import fk_and_jacobian, fk_frames, fk_tcp, jacobian
from pickbus.kin.ik import BaselineIK, IKSolver, ProductionIK
from pickbus.kin.panda import PandaModel
from pickbus.kin.poses import pose_error, top_down_pose

HELP = "IK benchmark: baseline vs production on >= 2000 seeded challenge poses; FK/Jacobian timing."

__all__ = ["HELP", "add_arguments", "run", "generate_poses", "BenchPose", "top_down_reach_ok"]

POS_TOL_M = 1e-4
ROT_TOL_RAD = 1e-3
BLOCK = 0.0508
PLATFORM_TOP = 0.200
GRASP_Z = PLATFORM_TOP + 0.025  # block centre, as in the report (0.225)
TURNTABLE_ARC = ((0.21, 20.0), (0.24, 30.0), (0.27, 35.0))  # radius m -> half-arc deg (challenge.md)

#: Fixed hover seeds (rad) per team and region: rounded top-down configurations over each
#: region's centre (blue static / goal / turntable; red is the mirror image).
SEEDS: dict[str, dict[str, tuple[float, ...]]] = {
    "blue": {"static": (0.30, 0.09, 0.0, -1.84, 0.0, 1.92, 1.08),
             "goal": (-0.32, 0.08, 0.03, -1.66, 0.0, 1.74, 0.49),
             "turntable": (-1.48, 0.74, -0.17, -0.93, 0.12, 1.66, -0.83)},
    "red": {"static": (-0.30, 0.09, 0.0, -1.84, 0.0, 1.92, 0.49),
            "goal": (0.32, 0.08, -0.03, -1.66, 0.0, 1.74, 1.08),
            "turntable": (1.48, 0.74, 0.17, -0.93, -0.12, 1.66, 2.40)},
}
#: Region centres in each team's base frame (x, y), m.
REGIONS: dict[str, dict[str, tuple[float, float]]] = {
    "blue": {"static": (0.562, 0.169), "goal": (0.562, -0.169), "turntable": (0.0, -0.990)},
    "red": {"static": (0.562, -0.169), "goal": (0.562, 0.169), "turntable": (0.0, 0.990)},
}


class BenchPose(NamedTuple):
    family: str  # static | goal | turntable
    team: str
    T: np.ndarray  # T_base_tcp (4, 4)
    seed: np.ndarray  # (7,) rad
    seed_name: str  # neutral | hover


def top_down_reach_ok(x: float, y: float, z: float, model: PandaModel = PandaModel()) -> bool:
    """Necessary geometric condition for a top-down TCP pose at (x, y, z) m (base frame): the
    wrist centre lies on a horizontal circle of radius a7 around the point ``flange_d + tcp``
    above the TCP; some point of it must be within [min, max] shoulder-wrist distance that the
    elbow (q4 inside its limits) allows. Joint limits of the other joints are ignored."""
    a, d = model.dh_a, model.dh_d
    a3, a4, d3, d5 = a[3], a[4], d[2], d[4]
    K0 = a3 * a3 + d3 * d3 + a4 * a4 + d5 * d5
    Kc, Ks = 2 * (a3 * a4 + d3 * d5), 2 * (d3 * a4 - a3 * d5)
    q4s = np.linspace(model.q_lower[3], model.q_upper[3], 2001)
    sw = np.sqrt(K0 + Kc * np.cos(q4s) + Ks * np.sin(q4s))
    r_min, r_max = float(sw.min()), float(sw.max())
    h = math.hypot(x, y)
    dz = z + model.tcp_offset_m + model.flange_d_m - d[0]
    near = math.hypot(max(0.0, h - abs(a[6])), dz)
    far = math.hypot(h + abs(a[6]), dz)
    return near <= r_max and far >= r_min


def _half_arc_rad(r: float) -> float:
    rs = [p[0] for p in TURNTABLE_ARC]
    ds = [p[1] for p in TURNTABLE_ARC]
    return math.radians(float(np.interp(r, rs, ds)))


def generate_poses(n: int = 2400, seed: int = 0, model: PandaModel = PandaModel()
                   ) -> tuple[list[BenchPose], list[BenchPose]]:
    """(poses inside the geometric reach, stack poses beyond it). ``n`` is split evenly over the
    three families and two teams; deterministic for a given ``seed``."""
    rng = np.random.default_rng(seed)
    neutral = model.neutral
    inside: list[BenchPose] = []
    beyond: list[BenchPose] = []
    per = max(1, n // 6)
    for team in ("blue", "red"):
        reg, seeds = REGIONS[team], SEEDS[team]

        def pick_seed(region: str) -> tuple[np.ndarray, str]:
            if rng.random() < 0.5:
                return neutral.copy(), "neutral"
            return np.array(seeds[region]), "hover"

        for _ in range(per):  # static platform
            cx, cy = reg["static"]
            x, y = cx + rng.uniform(-0.1, 0.1), cy + rng.uniform(-0.1, 0.1)
            z = GRASP_Z + float(rng.choice([0.0, 0.0, 0.10, 0.15]))
            s, sn = pick_seed("static")
            inside.append(BenchPose("static", team, top_down_pose(x, y, z, wrap_grasp_yaw(rng.uniform(0, 2 * math.pi))), s, sn))
        count = 0
        while count < per:  # goal platform stacks
            cx, cy = reg["goal"]
            n_below = int(rng.integers(0, 12))
            z = PLATFORM_TOP + n_below * BLOCK + BLOCK / 2 + float(rng.choice([0.0, 0.10]))
            x, y = cx + rng.uniform(-0.01, 0.01), cy + rng.uniform(-0.01, 0.01)
            s, sn = pick_seed("goal")
            p = BenchPose("goal", team, top_down_pose(x, y, z, wrap_grasp_yaw(rng.uniform(0, 2 * math.pi))), s, sn)
            if top_down_reach_ok(x, y, z, model):
                inside.append(p)
                count += 1
            else:
                beyond.append(p)
        for _ in range(per):  # turntable arc
            tx, ty = reg["turntable"]
            r = rng.uniform(0.21, 0.27)
            ang = rng.uniform(-1, 1) * _half_arc_rad(r)
            toward = math.atan2(-ty, -tx)  # direction from the turntable centre to the robot base
            x, y = tx + r * math.cos(toward + ang), ty + r * math.sin(toward + ang)
            z = GRASP_Z + float(rng.choice([0.0, 0.10]))
            s, sn = pick_seed("turntable")
            p = BenchPose("turntable", team, top_down_pose(x, y, z, rng.uniform(0, 2 * math.pi)), s, sn)
            (inside if top_down_reach_ok(x, y, z, model) else beyond).append(p)
    return inside, beyond


def _check(model: PandaModel, T: np.ndarray, q: np.ndarray) -> tuple[bool, float, float]:
    if not np.all(np.isfinite(q)):
        return False, math.nan, math.nan
    perr, rerr = pose_error(fk_tcp(q, model), T)
    inside = bool(np.all(q >= model.lower) and np.all(q <= model.upper))
    return inside and perr <= POS_TOL_M and rerr <= ROT_TOL_RAD, perr, rerr


def _time_us(fn: Any, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts) * 1e6)


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    t_all = np.array([x for r in rows for x in r["t"]]) * 1e3  # every timed solve, all passes
    t = np.array([r["t"] for r in rows]) * 1e3  # (poses, passes)
    ok = np.array([r["ok"] for r in rows])
    perr = np.array([r["perr"] for r in rows if r["ok"]])
    rerr = np.array([r["rerr"] for r in rows if r["ok"]])
    codes: dict[str, int] = {}
    for r in rows:
        codes[r["code"]] = codes.get(r["code"], 0) + 1
    fams: dict[str, float] = {}
    for fam in sorted({r["family"] for r in rows}):
        sel = [r["ok"] for r in rows if r["family"] == fam]
        fams[fam] = round(float(np.mean(sel)), 4)
    return {
        "n": len(rows),
        "success_rate": round(float(ok.mean()), 5),
        "median_ms": round(float(np.median(t_all)), 4),
        "p99_ms": round(float(np.percentile(t_all, 99)), 4),
        "mean_ms": round(float(t_all.mean()), 4),
        "median_ok_ms": round(float(np.median(t[ok])), 4) if ok.any() else None,
        "median_ms_per_pass": [round(float(np.median(t[:, k])), 4) for k in range(t.shape[1])],
        "mean_pos_err_m": float(perr.mean()) if perr.size else None,
        "mean_rot_err_rad": float(rerr.mean()) if rerr.size else None,
        "mean_iterations": round(float(np.mean([r["it"] for r in rows])), 2),
        "by_family": fams,
        "codes": codes,
    }


def _optimality(model: PandaModel, poses: list[BenchPose], prod: IKSolver, n_q7: int) -> dict[str, float]:
    """How close production's choice is to the best of an exhaustive closed-form sweep under the
    same selection cost (distance to the seed + joint centering): cost gaps, rad^2."""
    oracle = ProductionIK(model, local=False, n_q7=n_q7)
    if not isinstance(prod, ProductionIK):
        return {}
    gaps = []
    for p in poses:
        a, b = prod.solve(p.T, p.seed), oracle.solve(p.T, p.seed)
        if a.ok and b.ok:
            gaps.append(prod.selection_cost(a.q, p.seed) - prod.selection_cost(b.q, p.seed))
    g = np.array(gaps)
    return {"n": int(g.size), "frac_gap_le_0.01": round(float(np.mean(g <= 0.01)), 4),
            "frac_gap_le_0.1": round(float(np.mean(g <= 0.1)), 4), "median_gap": round(float(np.median(g)), 5),
            "max_gap": round(float(g.max()), 3), "frac_better_than_sweep": round(float(np.mean(g < -1e-6)), 4)}


#: Integer options of the bench: flag, default, help.
_INT_OPTIONS: tuple[tuple[str, int, str], ...] = (
    ("--n", 2400, "poses to generate (default %(default)s, min 6)"),
    ("--seed", 0, "pose-set seed (default %(default)s)"),
    ("--reps", 1, "timed passes over the set (default %(default)s)"),
    ("--chunk", 50, "poses a solver solves in a row before the next solver's turn (default %(default)s)"),
    ("--oracle-q7", 720, "q7 samples of the exhaustive sweep that grades production's choice (0: skip)"),
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print a JSON object as the last line")
    for flag, default, text in _INT_OPTIONS:
        parser.add_argument(flag, type=int, default=default, help=text)
    parser.add_argument("--no-early-stop", action="store_true",
                        help="skip the extra baseline variant that stops at the tolerance")


def run(args: argparse.Namespace) -> int:
    model = PandaModel()
    load_start = round(os.getloadavg()[0], 2)
    t_gen = time.perf_counter()
    poses, beyond = generate_poses(max(6, args.n), args.seed, model)
    t_gen = time.perf_counter() - t_gen
    solvers: dict[str, IKSolver] = {
        "baseline": BaselineIK(model),
        "production": ProductionIK(model),
    }
    if not args.no_early_stop:
        solvers["baseline_early_stop"] = BaselineIK(model, early_stop=True)
    print(f"pose set: {len(poses)} poses inside the geometric reach "
          f"({', '.join(f'{f}={sum(p.family == f for p in poses)}' for f in ('static', 'goal', 'turntable'))}), "
          f"{len(beyond)} stack poses beyond it; generated in {t_gen:.2f} s (seed {args.seed})")
    for s in solvers.values():  # warm-up
        s.solve(poses[0].T, poses[0].seed)
    rows: dict[str, list[dict[str, Any]]] = {k: [] for k in solvers}
    t_run = time.perf_counter()
    names = list(solvers)
    chunk = max(1, args.chunk)
    for rep in range(max(1, args.reps)):
        for c0 in range(0, len(poses), chunk):  # solvers take turns chunk by chunk (ABBA order)
            flip = (c0 // chunk + rep) % 2 == 1
            for name in names[::-1] if flip else names:
                for i in range(c0, min(c0 + chunk, len(poses))):
                    p = poses[i]
                    r = solvers[name].solve(p.T, p.seed)
                    if rep == 0:
                        good, perr, rerr = _check(model, p.T, r.q)
                        rows[name].append({"ok": bool(r.ok and good), "t": [r.solve_time_s], "perr": perr,
                                           "rerr": rerr, "it": r.iterations, "code": r.code.name,
                                           "family": p.family})
                    else:
                        rows[name][i]["t"].append(r.solve_time_s)
    t_run = time.perf_counter() - t_run
    out_solvers = {k: _summary(v) for k, v in rows.items()}
    optimality = _optimality(model, poses, solvers["production"], args.oracle_q7) if args.oracle_q7 > 0 else None
    beyond_codes: dict[str, dict[str, int]] = {}
    for name, s in solvers.items():
        hist: dict[str, int] = {}
        for p in beyond:
            c = s.solve(p.T, p.seed).code.name
            hist[c] = hist.get(c, 0) + 1
        beyond_codes[name] = hist
    q = model.neutral
    qb = np.random.default_rng(1).uniform(model.lower, model.upper, (1000, 7))
    timing = {
        "fk_all_frames_us": round(_time_us(lambda: fk_frames(q, model), 3000), 2),
        "fk_tcp_us": round(_time_us(lambda: fk_tcp(q, model), 3000), 2),
        "jacobian_us": round(_time_us(lambda: jacobian(q, model), 3000), 2),
        "fk_and_jacobian_us": round(_time_us(lambda: fk_and_jacobian(q, model), 3000), 2),
        "fk_batch_1000_us_per_config": round(_time_us(lambda: fk_frames(qb, model), 50) / 1000, 3),
    }
    base, prod = out_solvers["baseline"], out_solvers["production"]
    speedup = base["median_ms"] / prod["median_ms"] if prod["median_ms"] > 0 else math.inf
    result: dict[str, Any] = {
        "bench": "ik",
        "n_poses": len(poses),
        "seed": args.seed,
        "tolerance": {"pos_m": POS_TOL_M, "rot_rad": ROT_TOL_RAD},
        "solvers": out_solvers,
        "speedup": round(speedup, 2),
        "beyond_reach": {"n": len(beyond), "codes": beyond_codes},
        "timing": timing,
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "processor": platform.processor() or platform.machine(),
                    "loadavg_1m_start": load_start, "loadavg_1m_end": round(os.getloadavg()[0], 2)},
        "wall_s": round(t_run, 2),
    }
    if optimality is not None:
        result["solvers"]["production"]["optimality"] = optimality
    if "baseline_early_stop" in out_solvers:
        es = out_solvers["baseline_early_stop"]
        result["speedup_vs_early_stop"] = round(es["median_ms"] / prod["median_ms"], 2)
    for name, st in out_solvers.items():
        print(f"{name:20s} success {st['success_rate'] * 100:6.2f}%  median {st['median_ms']:8.3f} ms  "
              f"p99 {st['p99_ms']:8.3f} ms  mean iters {st['mean_iterations']:7.1f}  "
              f"by family {st['by_family']}  codes {st['codes']}")
    print(f"speedup (baseline median / production median): {result['speedup']:.1f}x"
          + (f"; vs early-stop baseline {result['speedup_vs_early_stop']:.1f}x" if "speedup_vs_early_stop" in result else ""))
    if optimality is not None:
        print(f"production selection cost vs a dense {args.oracle_q7}-point q7 sweep: {optimality}")
    print(f"beyond the geometric reach ({len(beyond)} stack poses): {beyond_codes}")
    print("timing: " + ", ".join(f"{k} {v}" for k, v in timing.items()))
    if args.json:
        print(json.dumps(result, sort_keys=True))
    return 0
