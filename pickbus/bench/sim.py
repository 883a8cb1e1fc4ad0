"""``pickbus bench sim``: real-time factor of the whole sim bridge process (physics, control,
rendering and publishing on the bus through a router), for three configurations:
one team without camera, one team with its camera at 30 Hz, two teams with cameras.

RTF = sim seconds / wall seconds of the run loop, read from the bridge's own "sim stopped" log
record (start-up excluded). JSON keys: rtf_one_team_no_camera, rtf_one_team_camera,
rtf_two_teams_cameras, sim_seconds.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

from pickbus.bus.config import free_port

HELP = "Sim real-time factor: one team without camera, one with camera, two teams with cameras."

CONFIGS = {
    "rtf_one_team_no_camera": ["--teams", "blue", "--no-camera"],
    "rtf_one_team_camera": ["--teams", "blue"],
    "rtf_two_teams_cameras": ["--teams", "red,blue"],
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--duration", type=float, default=10.0, help="sim seconds per configuration")


def _one(extra: list[str], duration: float) -> float:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    env = dict(os.environ, PICKBUS_ROUTER=endpoint, PICKBUS_LISTEN=endpoint, PICKBUS_LOG_FORMAT="json",
               PICKBUS_CELL="bench")
    router = subprocess.Popen([sys.executable, "-m", "pickbus.cli.main", "router"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(0.5)
        env.pop("PICKBUS_LISTEN")
        r = subprocess.run([sys.executable, "-m", "pickbus.cli.main", "sim", "--speed", "max", "--duration",
                            str(duration), *extra], env=env, capture_output=True, text=True, timeout=duration * 30 + 120)
        for line in r.stderr.splitlines()[::-1]:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if rec.get("msg") == "sim stopped":
                return float(rec["sim_time"]) / float(rec["wall"])
        raise RuntimeError("sim did not report: " + r.stderr[-2000:])
    finally:
        router.terminate()
        router.wait(10)


def run(args: argparse.Namespace) -> int:
    out: dict[str, float] = {}
    for name, extra in CONFIGS.items():
        out[name] = round(_one(extra, args.duration), 3)
        print(f"{name:28s} RTF {out[name]:.2f}")
    out["sim_seconds"] = args.duration
    if args.json:
        print(json.dumps(out))
    return 0
