"""franky-sim, the libfranka protocol peer, as a process for the gateway's tests and bench, and
``pickbus gateway`` started against it (:func:`start_gateway`; its limits :func:`gateway_spec`,
its status :func:`fresh_status`, the peer's real-time factor :func:`peer_rtf`).

It lives in its own venv (``make franky-sim``: ``$PICKBUS_CACHE/franky-sim-venv``, default
``~/.cache/pickbus``) because it pulls in pinocchio; robot on TCP 1337, gripper on 1338, on 127.0.0.1.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from bridge.interface import RobotSpec
from bridge.real.config import load_config, spec_for
from pickbus.bus.config import BusConfig
from pickbus.bus.node import Subscriber
from pickbus.testing.match_runner import CLI
from pickbus.testing.procs import Proc, proc_env, start_proc
from pickbus.v1 import common_pb2
from pickbus.world.config import load_world

__all__ = ["FRANKY_SIM", "start_franky_sim", "start_gateway", "gateway_spec", "fresh_status", "peer_rtf"]

FRANKY_SIM = Path(os.environ.get("PICKBUS_CACHE") or Path.home() / ".cache" / "pickbus") / "franky-sim-venv" / \
    "bin" / "franky-sim"


def start_franky_sim(timeout_s: float = 180.0) -> Proc:
    """franky-sim (MuJoCo backend) on loopback, returned once it says it listens."""
    proc = start_proc("franky-sim", [str(FRANKY_SIM), "-s", "mujoco", "--hostname", "127.0.0.1"])
    deadline = time.monotonic() + timeout_s
    while "Connect to the server" not in proc.log():
        if not proc.alive() or time.monotonic() > deadline:
            proc.stop()
            raise RuntimeError("franky-sim did not start:\n" + proc.log()[-3000:])
        time.sleep(0.5)
    return proc


def start_gateway(bus: BusConfig, model: str, control: str, arm: str = "blue") -> Proc:
    """``pickbus gateway`` to franky-sim on 127.0.0.1 (``--model``, ``--control``), no lease reservation;
    ``--no-external-torque``: franky-sim reports the measured joint torques as ``tau_ext_hat_filtered``."""
    return start_proc(f"gateway-{model}-{control}", [*CLI, "gateway", "--robot-ip", "127.0.0.1", "--model", model,
                                                     "--realtime-ignore", "--arm", arm, "--control", control,
                                                     "--no-external-torque"], env=proc_env(bus))


def fresh_status(svc: Subscriber[common_pb2.ServiceStatus], pid: int, timeout_s: float = 10.0) -> common_pb2.ServiceStatus:
    """The next status of the gateway process ``pid`` published after this call."""
    svc.drain()
    deadline = time.monotonic() + timeout_s
    while True:
        m = svc.recv(timeout_s=max(0.01, deadline - time.monotonic()))
        if m.pid == pid:
            return m


def peer_rtf(svc: Subscriber[common_pb2.ServiceStatus], pid: int, window_s: float = 4.0) -> float:
    """The peer's real-time factor: the gateway's control cycles per wall second / 1 kHz."""
    def cycles() -> tuple[float, int]:
        m = fresh_status(svc, pid)
        return time.monotonic(), next((c.value for c in m.counters if c.name == "cycles"), 0)

    t0, c0 = cycles()
    time.sleep(window_s)
    t1, c1 = cycles()
    return max((c1 - c0) / max(t1 - t0, 1e-3) / 1000.0, 0.05)


def gateway_spec(model: str) -> RobotSpec:
    return spec_for(load_config(None, model=model), load_world())
