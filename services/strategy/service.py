"""``pickbus strategy``: one team's match strategy as a bus service (see the package docstring).

Settings: :class:`.settings.StrategySettings` (``--team blue|red``, ``--policy
static|periodic|predictive``, ``--duration``, each with its ``PICKBUS_*`` variable), plus the common
bus flags. The instance is named ``strategy-<team>``. It waits for the sim clock, plays the match
(:class:`.match_fsm.MatchFsm`), then idles (its status stays up) until SIGTERM.

State on the bus (:mod:`.resume`): the match's end comes from the referee's latched MatchStart (else
sim t = 0 + ``--duration``); the strategy publishes its StrategyState latched (1 Hz and on change).
Started more than RESUME_AFTER_S after the match start (a restart, ``pickbus swap``), it resumes:
from the predecessor's StrategyState when there is one, and from observation (gripper, goal and
static platforms) in any case.

Fault points (``PICKBUS_FAULTS``, see :mod:`pickbus.faults`): ``strategy.grasp_high`` aims the next
static grasp 4 cm too high; an unknown ``strategy.*`` name is refused at start.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from pickbus import faults
from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.errors import ConfigError
from pickbus.log import kv
from pickbus.bus.deps import ROBOT
from pickbus.service import ServiceRuntime
from pickbus.v1 import common_pb2
from pickbus.world.config import load_world

from .match_fsm import MatchFsm
from .policies import POLICIES
from .settings import StrategySettings
from .resume import RESUME_AFTER_S
from .state_msg import MatchWindow, read_state

__all__ = ["HELP", "add_arguments", "run"]

HELP = f"Run one team's match strategy ({' | '.join(POLICIES)}) over the bus."


#: the settings this verb reads (``pickbus config``)
SETTINGS = StrategySettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    StrategySettings.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    cfg = StrategySettings.from_args(args)
    try:
        faults.check("strategy.")
    except ConfigError as exc:
        raise SystemExit(str(exc)) from None
    world = load_world(Path(cfg.world)) if cfg.world else load_world()
    name = cfg.name or f"strategy-{cfg.team}"
    holder: dict[str, Any] = {}

    def status() -> common_pb2.ServiceStatus:
        fsm = holder.get("fsm")
        if "rt" not in holder:  # the first status, before the runtime is handed back
            return common_pb2.ServiceStatus(service=name, state=common_pb2.ServiceStatus.STARTING, phase="starting")
        node: Node = holder["rt"].node
        if fsm is None:
            return node.status_message(state=common_pb2.ServiceStatus.STARTING, phase="starting")
        return node.status_message(phase=fsm.m.state.value, extra=[("stack", fsm.m.stack.count)])

    needs = [f"perception-{cfg.team}", "kinematics", "gripper", ROBOT]
    with ServiceRuntime(name, cfg, status_fn=status, needs=needs) as rt:
        holder["rt"] = rt
        rt.log.info("strategy starting", extra=kv(team=cfg.team, policy=cfg.policy, duration=cfg.duration))
        if not rt.node.clock.wait_for_sim(cfg.start_timeout):
            rt.log.error("no sim clock", extra=kv(timeout_s=cfg.start_timeout))
            return 1
        window = MatchWindow(rt.node, cfg.duration)
        t0 = rt.node.clock.now()  # bus s when this strategy joined (the sim keeps running meanwhile)
        if t0 > RESUME_AFTER_S:
            window.wait(1.5)  # latched at 1 Hz: there within a second once the referee runs
        late = t0 - window.start_s > RESUME_AFTER_S
        prior = read_state(rt.node, cfg.team, 2.0) if late else None
        rt.log.info("match window", extra=kv(start_s=window.start_s, duration_s=window.duration_s,
                                             from_bus=window.seen.is_set(), resuming=late,
                                             prior_state=None if prior is None else prior.phase))
        fsm = MatchFsm(rt.node, world, cfg.team, cfg.policy, cfg.duration, rt.stop, window=window,
                       resuming=late, prior=prior)
        fsm.publisher.start()
        holder["fsm"] = fsm
        worker = rt.node.spawn("match", fsm.run)  # a lockstep participant's logic thread
        rt.detach()
        while worker.is_alive() and not rt.stop.is_set():
            worker.join(timeout=0.5)
        if rt.stop.is_set():
            worker.join(timeout=5.0)
        else:
            rt.log.info("match over, idling until stopped", extra=kv(state=fsm.m.state.value, stack=fsm.m.stack.count))
            rt.wait()
        fsm.publisher.close()
    return 0
