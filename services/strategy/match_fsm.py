"""The match state machine: static blocks first, then the turntable policy, until the match ends.

States (``State``) and their handlers live in :class:`MatchFsm`; what they know and decide on is
the match model ``MatchFsm.m`` (:class:`.model.MatchModel`, shared with :mod:`.resume`,
:mod:`.escalate` and the published state, :mod:`.state_msg`). Every transition is logged as
``from -> to (why)`` and counted (``state_<name>``), and the current state is the status phase.

Common states::

    INIT -> SPOT_STATIC -> PICK_STATIC -> CALIBRATE (first block only) -> MEASURE_TOP
    INIT -> RESUME (started mid-match: model rebuilt from the bus, see :mod:`.resume`) -> PLACE | ...
                         \\-> (failed grasp: counted, retried from a fresh SPOT_STATIC)
    PICK_STATIC -> PLACE -> MEASURE_TOP -> SPOT_STATIC | <policy's dynamic phase>
    MEASURE_TOP (stack confirmed from perception after every placement) -> REBUILD (toppled: why)
    REBUILD (look for the fallen blocks) -> PICK_FALLEN (when it scores more) -> PLACE ...
    RECENTRE (a block held off-centre: set down, re-grasped turned 90 deg) -> PLACE
    RECOVER (a motion failed: lift clear; keep a held block) -> PLACE | SPOT_STATIC | dynamic
    PLACE after two identical failures: another approach, a re-grasp, the block set aside
                         (:mod:`.escalate` over :mod:`.failures`: never a third identical try)
    PARK (match over or nothing left) -> DONE

Dynamic phase per policy (:mod:`.policies` says where it starts and resumes):

* static:     none (PARK once the static blocks are stacked).
* periodic:   PERIODIC_APPROACH -> PERIODIC_CAPTURE -> PERIODIC_LEAVE -> RECENTRE -> PLACE ...
* predictive: OBSERVE_TURNTABLE -> CHOOSE_TARGET -> INTERCEPT -> PLACE -> MEASURE_TOP -> CHOOSE_TARGET ...

Nothing here reads ground truth: only detections, tracks and predictions (perception), kinematics
(local IK, the planning service), motions and the gripper, over the bus.
"""

from __future__ import annotations

import json
import logging
import threading
from typing import Callable, Hashable

import numpy as np

from pickbus import faults
from pickbus.bus.node import Node
from pickbus.client import Detections
from pickbus.errors import PickbusError
from pickbus.log import kv
from pickbus.geometry import grasp_yaw
from pickbus.world.config import WorldConfig

from . import periodic as periodic_policy
from . import predictive as predictive_policy
from .arm_port import BusArmPort
from .escalate import place_plan, set_aside
from .geometry import F64
from .handeye import calibrate_with_first_block
from .motion import Motion, MotionFailed
from .observe import kind_of
from .model import MatchModel, MatchPorts, MatchStats
from .policies import POLICIES
from .rebuild import FALLEN_PICK_S, check_stack, find_fallen, free_site, rebuild_scores_more
from .stacking import HeldBlock, leave_stack, look_at, place_block, place_tilt, retreat_from_top, set_down
from .resume import resume
from .state_msg import MatchWindow, StatePublisher
from .states import State
from .static import StaticTarget, pick_static, spot_static
from pickbus.v1 import match_pb2

__all__ = ["State", "MatchFsm", "POLICIES", "MatchStats", "MatchModel"]

_log = logging.getLogger("pickbus.strategy.fsm")

#: Fault point (armed by ``PICKBUS_FAULTS=strategy.grasp_high``, see :mod:`pickbus.faults`).
GRASP_HIGH = faults.point("strategy.grasp_high", "the next static grasp is aimed 4 cm too high (a wrong "
                          "observation): the width check fails and the block is retried from a fresh look")


#: Sim s from an interception's end to the hand clear of the stack after the placement (place_block
#: with its slow release and retreat took 6-7.5 s in matches; the referee counts only released blocks,
#: so the last interception must leave this much before the end).
PLACE_AND_CLEAR_S = 10.0


#: s: a next interception further away than this is preceded by a fresh look at the arc (2-4 s, in
#: the slack), which may show a block not yet in the model that comes sooner (a 10 s wait for a
#: known block let an unseen one pass in a bench run, 12 s was the threshold then).
LOOK_FIRST_S = 7.0

#: s added to the measured interception cycle when choosing the order two interceptions ahead.
CYCLE_MARGIN_S = 1.0


#: States whose first motion is a large joint move away from wherever the hand is.
LEAVES_STACK_AREA = frozenset({State.SPOT_STATIC, State.OBSERVE_TURNTABLE, State.INTERCEPT, State.PERIODIC_APPROACH,
                               State.RECENTRE, State.REBUILD, State.PICK_FALLEN})


class MatchFsm:
    """One team's match. ``run()`` blocks until the match is over or ``stop`` is set."""

    def __init__(self, node: Node, world: WorldConfig, team: str, policy: str, duration_s: float,
                 stop: threading.Event, *, max_attempts: int = 3, window: MatchWindow | None = None,
                 resuming: bool = False, prior: match_pb2.StrategyState | None = None) -> None:
        self.node = node
        #: what this team believes about its match (:mod:`.model`): every handler's state
        self.m = MatchModel.for_team(world, team, policy, max_attempts)  # ConfigError naming the policies
        self.motion = Motion(BusArmPort(node, team, world, stop=stop), world)
        self.perceiver = Detections(node, team, names=[s.name for s in world.block_specs])
        self.ports = MatchPorts(node, self.motion, self.perceiver)
        self.window = window
        self._duration = float(duration_s)
        self.resuming = resuming  #: started mid-match: RESUME after INIT
        self.prior = prior  #: the predecessor's StrategyState (None: rebuild from observation alone)
        #: publishes the model as StrategyState (:meth:`StatePublisher.start` once the match runs)
        self.publisher = StatePublisher(node, self.m)
        self.stop = stop
        self.attempt: Hashable = None  #: the plan signature the current handler is trying (None: none)
        self._state_t0 = 0.0
        self._handlers: dict[State, Callable[[], tuple[State, str]]] = {
            State.INIT: self._init, State.SPOT_STATIC: self._spot_static, State.PICK_STATIC: self._pick_static,
            State.CALIBRATE: self._calibrate, State.PLACE: self._place, State.MEASURE_TOP: self._measure_top,
            State.RECENTRE: self._recentre, State.RECOVER: self._recover,
            State.PERIODIC_APPROACH: self._periodic_approach, State.PERIODIC_CAPTURE: self._periodic_capture,
            State.PERIODIC_LEAVE: self._periodic_leave, State.OBSERVE_TURNTABLE: self._observe_turntable,
            State.CHOOSE_TARGET: self._choose_target, State.INTERCEPT: self._intercept, State.PARK: self._park,
            State.REBUILD: self._rebuild, State.PICK_FALLEN: self._pick_fallen,
            State.RESUME: lambda: resume(self.m, self.ports, self.prior, self.after_stack),
        }

    # -- clock -----------------------------------------------------------------------------------

    def now(self) -> float:
        return self.node.clock.now()

    @property
    def duration(self) -> float:
        """Bus time (s) at which the match ends: the MatchStart's start + length, else sim t = 0 + --duration."""
        return self.window.end_s if self.window is not None else self._duration

    def remaining(self) -> float:
        return self.duration - self.now()

    # -- loop ------------------------------------------------------------------------------------

    def goto(self, to: State, why: str) -> None:
        """Log and count one transition."""
        t = self.now()
        dt = t - self._state_t0
        self.m.stats.by_state_s[self.m.state.value] = self.m.stats.by_state_s.get(self.m.state.value, 0.0) + dt
        _log.info(f"{self.m.state.value} -> {to.value} ({why})",
                  extra=kv(event="transition", src=self.m.state.value, dst=to.value, why=why, t=round(t, 3),
                           held=self.m.held.name if self.m.held else None, stack=self.m.stack.count))
        self.node.counters.inc(f"state_{to.value.lower()}")
        self.m.stats.transitions += 1
        self.m.state = to
        self._state_t0 = t
        self.publisher.changed()
        self.node.publish_status_here()   # each phase on the bus, however short (a swap's RESUME -> ...)

    def run(self) -> MatchStats:
        """Play until DONE (match over) or stop; returns the stats."""
        self._state_t0 = self.now()
        while self.m.state != State.DONE and not self.stop.is_set():
            handler = self._handlers[self.m.state]
            self.attempt = None
            try:
                if self.m.state in LEAVES_STACK_AREA:
                    leave_stack(self.motion, self.m.stack)  # never start a big joint move next to the stack
                nxt, why = handler()
            except MotionFailed as exc:
                if exc.code == "stopped" or self.stop.is_set():
                    break
                self.node.counters.inc("motion_failed")
                self.node.counters.inc(f"motion_failed_{exc.code}")
                if "NOT_LEASE_HOLDER" in str(exc):
                    self._reacquire_lease(str(exc))
                nxt, why = State.RECOVER, f"{self.m.state.value.lower()} failed: {exc}"
            except PickbusError as exc:
                self.node.counters.inc("bus_error")
                nxt, why = State.RECOVER, f"{self.m.state.value.lower()} bus error: {exc}"
            if self.attempt is not None and nxt == State.RECOVER:
                n = self.m.failures.record(self.m.state.value, self.attempt, why, self.now())
                why = f"{why} [failure {n} of plan {self.attempt}]"
            if self.remaining() <= 0 and nxt not in (State.PARK, State.DONE):
                nxt, why = State.PARK, f"match over at t={self.now():.1f} s"
            self.goto(nxt, why)
        self.summary()
        return self.m.stats

    def _reacquire_lease(self, why: str) -> None:
        """The bridge freed the arm's lease while this strategy still ran (its token vanished for a
        moment: a router restart, a cut link): take it again (a live other holder keeps it)."""
        try:
            self.motion.reacquire_lease()
            self.node.counters.inc("lease_reacquired")
            _log.warning("arm lease acquired again", extra=kv(why=why))
        except PickbusError as exc:
            self.node.counters.inc("lease_reacquire_failed")
            _log.warning("arm lease not acquired again", extra=kv(error=str(exc)))

    def summary(self) -> None:
        snap = self.node.counters.snapshot()
        s = self.m.stats
        _log.info("strategy summary", extra=kv(
            event="summary", team=self.m.team, policy=self.m.policy.name, static_placed=s.static_placed,
            dynamic_placed=s.dynamic_placed, grasp_failures=s.grasp_failures, grasp_retries=s.grasp_retries,
            t_fourth_static_s=None if s.t_fourth_static_s is None else round(s.t_fourth_static_s, 2),
            place_failures=s.place_failures, recoveries=s.recoveries, transitions=s.transitions,
            calibrated=self.m.corr.calibrated, calibration=self.m.corr.summary(),
            omega=self.m.turntable.omega, by_state_s={k: round(v, 1) for k, v in s.by_state_s.items()},
            counters={k: v for k, v in snap.items() if k not in ("received", "dropped")}))

    # -- helpers ---------------------------------------------------------------------------------

    def after_stack(self) -> tuple[State, str]:
        """What to do once the hand is free (after a place or a failed pick)."""
        if self.m.static_possible():
            return State.SPOT_STATIC, "static blocks first"
        fallen = self._fallen_next(self._turntable_left())
        if fallen is not None:
            return fallen
        if self.m.policy.entry is not None and self.m.stack.full:
            return State.PARK, "the stack is as high as the arm reaches"
        return self.m.policy.resume(self.m.turntable.omega is not None and self._fresh_candidates())

    def _fallen_next(self, turntable_left: int, why: str = "") -> tuple[State, str] | None:
        """PICK_FALLEN when a fallen block in reach scores more per second than the turntable
        (dynamic ones first, then the nearest; with ``turntable_left`` 0 any fallen block does), or None."""
        if not self.m.fallen or self.m.stack.full or self.remaining() <= FALLEN_PICK_S + 2.0:
            return None
        order = sorted(range(len(self.m.fallen)), key=lambda i: (not self.m.fallen[i].name.startswith("dynamic"), i))
        f = self.m.fallen[order[0]]
        if not rebuild_scores_more(f, turntable_left):
            return None
        self.m.fallen.insert(0, self.m.fallen.pop(order[0]))
        return State.PICK_FALLEN, (why or f"rebuild with {f.name} (scores more than the turntable, "
                                          f"{turntable_left} block(s) left there)")

    def _fresh_candidates(self, max_age_s: float = 40.0) -> bool:
        t = self.now()
        return any(t - b.t_s < max_age_s for b in self.m.turntable.blocks.values())

    # -- common states ---------------------------------------------------------------------------

    def _init(self) -> tuple[State, str]:
        self.motion.q()  # joint state present
        if self.resuming:
            return State.RESUME, f"started mid-match (t={self.now():.1f} s): rebuild from the bus"
        self.motion.open()
        return State.SPOT_STATIC, "gripper open, joint state live"

    def _spot_static(self) -> tuple[State, str]:
        self.m.targets = spot_static(self.motion, self.perceiver, self.m.geo, self.m.corr,
                                     self.m.static_done | self.m.given_up())
        if not self.m.targets:
            self.node.counters.inc("static_none_seen")
            if self.m.attempts.get("_spot", 0) >= 2 or len(self.m.static_done) >= 4:
                self.m.attempts["_spot"] = 0
                self.m.static_done |= self.m.static_names()  # nothing left to see
                return self._after_static_exhausted()
            self.m.attempts["_spot"] = self.m.attempts.get("_spot", 0) + 1
            return State.SPOT_STATIC, "no static block seen: look again"
        return State.PICK_STATIC, f"{len(self.m.targets)} static block(s) seen: {self.m.targets[0].name} first"

    def _after_static_exhausted(self) -> tuple[State, str]:
        if self.m.policy.entry is None:
            return State.PARK, "no static block left"
        return self.m.policy.entry, "static platform empty: turntable"

    def _pick_static(self) -> tuple[State, str]:
        tgt = self.m.targets[0]
        z_fault = 0.0
        if GRASP_HIGH.fire():
            z_fault = 0.04
            _log.warning("fault point strategy.grasp_high: this grasp is aimed 4 cm too high", extra=kv(block=tgt.name))
        held, why = pick_static(self.motion, self.perceiver, self.m.geo, self.m.corr, tgt, z_fault=z_fault)
        if held is None:
            self.m.attempts[tgt.name] = self.m.attempts.get(tgt.name, 0) + 1
            self.m.stats.grasp_failures += 1
            self.m.stats.grasp_retries += 1
            self.node.counters.inc("grasp_retries")
            _log.warning("static pick failed", extra=kv(block=tgt.name, attempt=self.m.attempts[tgt.name], why=why))
            if self.m.attempts[tgt.name] >= self.m.max_attempts:
                return self.after_stack()[0], f"giving up {tgt.name} after {self.m.attempts[tgt.name]} attempts"
            return State.SPOT_STATIC, f"grasp of {tgt.name} failed ({why}): retry from a fresh observation"
        self.m.held = held
        if not self.m.corr.calibrated and self.m.stack.count == 0:
            return State.CALIBRATE, f"{held.name} held: first block, calibrate camera on it"
        return State.PLACE, f"{held.name} held"

    def _calibrate(self) -> tuple[State, str]:
        assert self.m.held is not None
        held = self.m.held
        n_before = self.m.stack.count
        ok, why = calibrate_with_first_block(self.motion, self.perceiver, self.m.geo, self.m.stack, held, self.m.corr)
        if self.m.stack.count > n_before:  # the block is on the stack either way
            self.m.held = None
            self._placed(held)
            if ok:
                return self.after_stack()[0], "calibrated: " + json.dumps(self.m.corr.summary())
            return State.MEASURE_TOP, f"calibration incomplete ({why})"
        if self.motion.holding():
            return State.PLACE, f"calibration failed ({why}), block still held: place it"
        self.m.held = None
        return State.SPOT_STATIC, f"calibration failed ({why}) and the block is not held"

    def _turntable_left(self) -> int:
        """Turntable blocks seen in the last 40 s that are neither on the stack nor known fallen."""
        if self.m.policy.entry is None:
            return 0
        t = self.now()
        known = self.m.placed_names | self.m.fallen_tried | {f.name for f in self.m.fallen}
        return len([n for n, b in self.m.turntable.blocks.items() if t - b.t_s < 40.0 and n not in known])

    def _placed(self, held: HeldBlock) -> None:
        if held.name in self.m.placed_names:  # a fallen block back on the stack
            self.node.counters.inc("restacked")
            return
        self.m.placed_names.add(held.name)
        if held.kind == "static":
            self.m.static_done.add(held.name)
            self.m.stats.static_placed += 1
            if self.m.stats.static_placed == 4 and self.m.stats.t_fourth_static_s is None:
                self.m.stats.t_fourth_static_s = self.now()
        else:
            self.m.stats.dynamic_placed += 1

    def _place(self) -> tuple[State, str]:
        if self.m.held is None:
            return self.after_stack()[0], "nothing held"
        if not self.motion.holding():
            self.node.counters.inc("lost_before_place")
            self.m.held = None
            return State.RECOVER, "block lost before placing"
        if not self.m.held.centred:
            return State.RECENTRE, f"{self.m.held.name} held off-centre"
        if self.m.stack.full:
            return State.PARK, "the stack is as high as the arm reaches"
        base, opt = place_plan(self.m, self.node, self.m.held)
        if opt is None:
            return set_aside(self.m, self.ports, self.m.held, base, self.after_stack)
        self.attempt = (base, opt.name)
        if opt.name == "regrasp":  # an action, not a try: used up when taken
            self.m.failures.record(State.PLACE.value, self.attempt, "regrasp taken", self.now())
            self.m.held.centred = False
            return State.RECENTRE, f"{self.m.held.name}: placing failed twice directly and twice guarded: pick it again"
        r = place_block(self.motion, self.m.geo, self.m.stack, self.m.held, guarded_approach=opt.name != "direct")
        if not r.ok:
            self.m.stats.place_failures += 1
            if r.why == "unreachable":
                self.m.stack.full = True
                return State.PARK, f"cannot reach above a {self.m.stack.count}-block stack"
            return State.RECOVER, f"place failed ({opt.name}): {r.why}"
        held, self.m.held = self.m.held, None
        self.m.place_retries = 0
        self.m.failures.clear(State.PLACE.value)
        self._placed(held)
        return State.MEASURE_TOP, f"{held.name} on the stack ({self.m.stack.count} high, {opt.name})"

    def _measure_top(self) -> tuple[State, str]:
        """After every placement: confirm the stack (count and top pose) from perception; a topple
        goes to REBUILD with its reason."""
        chk = check_stack(self.motion, self.perceiver, self.m.geo, self.m.stack, self.m.corr)
        if chk.verdict == "toppled":
            self.m.fallen = chk.fallen
            return State.REBUILD, chk.why
        nxt, why = self.after_stack()
        return nxt, f"{chk.verdict}: {chk.why}; {why}"

    def _rebuild(self) -> tuple[State, str]:
        """After a topple: look for the fallen blocks the arm reaches (nearest first)."""
        exclude = {b.name for b in self.m.stack.blocks} | self.m.fallen_tried
        seen = find_fallen(self.motion, self.perceiver, self.m.geo, self.m.stack, self.m.corr, exclude)
        self.m.fallen = seen or [f for f in self.m.fallen if f.name not in exclude]
        if self.m.stack.count == 0:  # nothing standing: a new stack where no fallen block lies
            self.m.stack.site = free_site(self.m.geo, self.m.stack.site, [f.p for f in self.m.fallen])
        nxt, why = self.after_stack()
        return nxt, f"{len(self.m.fallen)} fallen block(s) in reach {[f.name for f in self.m.fallen]}; {why}"

    def _pick_fallen(self) -> tuple[State, str]:
        """Pick the nearest fallen block like a static one (a fresh look above it first)."""
        tgt = self.m.fallen.pop(0)
        self.m.fallen_tried.add(tgt.name)
        held, why = pick_static(self.motion, self.perceiver, self.m.geo, self.m.corr, tgt)
        if held is None:
            self.m.stats.grasp_failures += 1
            return self.after_stack()[0], f"pick of fallen {tgt.name} failed ({why})"
        held.kind = kind_of(tgt.name)
        self.m.held = held
        self.node.counters.inc("fallen_picked")
        return State.PLACE, f"fallen {tgt.name} held: back on the stack"

    def _recentre(self) -> tuple[State, str]:
        """A block held off-centre: set it down on a free spot of the table, look at it,
        and pick it again like a static block (centred, with its yaw and name from the camera)."""
        assert self.m.held is not None
        spot = self.m.geo.spare_site()
        surf = set_down(self.motion, self.m.geo, self.m.held, spot)
        held, self.m.held = self.m.held, None
        if surf is None:
            if self.motion.holding():
                self.m.held = held
                held.centred = True
                return State.PLACE, "could not set it down (no contact): place it as it is"
            return State.RECOVER, "block lost while setting it down"
        views = self._look_blocks(spot, surf + self.m.geo.edge)
        near = [(float(np.linalg.norm(p[:2] - spot[:2])), n, p, yaw) for n, (p, yaw) in views.items()]
        near = [v for v in near if v[0] < 0.06]
        if not near:
            self.node.counters.inc("recentre_not_seen")
            return self.after_stack()[0], "set-down block not seen: leave it"
        _, name, p, yaw = min(near)
        got, why = pick_static(self.motion, self.perceiver, self.m.geo, self.m.corr, StaticTarget(name, p, yaw, self.now()),
                               refine=False)
        if got is None:
            self.m.stats.grasp_failures += 1
            return self.after_stack()[0], f"re-grasp of {name} failed ({why})"
        got.kind = "dynamic" if name.startswith("dynamic") else "static"
        if not got.centred:
            # picked like a static block but with an uncalibrated camera (a calibration that timed
            # out on a loaded machine): as centred as a pick gets here; another recentre would loop
            self.node.counters.inc("recentred_uncalibrated")
            got.centred = True
        self.m.held = got
        self.node.counters.inc("recentred")
        return State.PLACE, f"{name} re-grasped centred"

    def _look_blocks(self, xy: F64, top_z: float, distance: float = 0.17) -> dict[str, tuple[F64, float]]:
        """Corrected (centre, grasp yaw) of the blocks seen from the camera ``distance`` above ``xy``."""
        res = look_at(self.motion, self.perceiver, self.m.geo, xy, top_z, distance)
        if res is None:
            return {}
        views, T_bc = res
        out = {}
        for n, v in views.items():
            T = np.eye(4)
            T[:3, :3], T[:3, 3] = v.R, v.p
            Tc = self.m.corr.correct_pose(T, T_bc)
            out[n] = (Tc[:3, 3].copy(), grasp_yaw(Tc[:3, :3]))
        return out

    def _recover(self) -> tuple[State, str]:
        """Brake, then lift straight up (never a free joint move: the stack may be near)."""
        self.m.stats.recoveries += 1
        self.node.counters.inc("recoveries")
        t = self.now()
        self.m.recover_times = [x for x in self.m.recover_times if t - x < 2.0] + [t]
        if len(self.m.recover_times) > 5:  # failing over and over within 2 s of sim time: robot gone?
            self.node.counters.inc("recover_backoff")
            _log.error("repeated failures: backing off", extra=kv(failures=len(self.m.recover_times), t=round(t, 2)))
            self.motion.sleep(1.0)
        self.motion.halt()
        T = self.motion.tcp()
        near_top = (float(np.linalg.norm(T[:2, 3] - self.m.stack.top_xy())) < 0.08
                    and float(T[2, 3]) < self.m.stack.top_z() + 0.06)
        try:
            if near_top and not self.motion.holding():
                self.node.counters.inc("recover_off_stack")
                retreat_from_top(self.motion, T, self.m.geo.edge)
            else:
                up = T.copy()
                up[2, 3] = float(T[2, 3]) + 0.06
                self.motion.line(up, velocity_scale=0.4, max_speed=0.1)
        except MotionFailed as exc:
            self.node.counters.inc("recover_no_lift")
            _log.warning("could not lift during recovery", extra=kv(error=str(exc)))
        if self.m.held is not None and self.motion.holding():
            if self.m.stack.full:
                return State.PARK, "stack at the reach limit: keep the block"
            self.m.place_retries += 1
            if self.m.place_retries % 2 == 0:  # placing fails again and again: is the stack what we believe?
                chk = check_stack(self.motion, self.perceiver, self.m.geo, self.m.stack, self.m.corr)
                return State.PLACE, f"recovered with the block in hand; stack re-checked ({chk.verdict}: {chk.why})"
            return State.PLACE, "recovered with the block in hand"
        if self.m.held is not None:
            self.node.counters.inc("lost_in_recovery")
            self.m.held = None
        try:  # a gripper command cut short (a timeout) can leave the fingers closed: open them for the next pick
            self.motion.open()
        except MotionFailed as exc:
            self.node.counters.inc("recover_no_open")
            _log.warning("could not open the hand during recovery", extra=kv(error=str(exc)))
        return self.after_stack()[0], "recovered, hand free"

    def _park(self) -> tuple[State, str]:
        try:
            T = self.motion.tcp()
            if float(T[2, 3]) < self.m.stack.top_z() + 0.08 and self.remaining() > -5:
                up = T.copy()
                up[2, 3] = min(0.72, self.m.stack.top_z() + 0.12)
                self.motion.line(up, velocity_scale=0.4)
        except MotionFailed:
            pass
        return State.DONE, "parked"

    # -- periodic --------------------------------------------------------------------------------

    def _periodic_approach(self) -> tuple[State, str]:
        if self.remaining() < 12.0:
            return State.PARK, "too little time left for a capture"
        periodic_policy.approach_capture(self.motion, self.m.geo)
        self.m.periodic_descents += 1
        return State.PERIODIC_CAPTURE, f"at the capture pose (descent {self.m.periodic_descents})"

    def _periodic_capture(self) -> tuple[State, str]:
        got = periodic_policy.capture_cycles(self.motion, self.m.geo, self.stop, self.duration - 6.0)
        return State.PERIODIC_LEAVE, "block captured (width in band)" if got else "no block in 8 cycles"

    def _periodic_leave(self) -> tuple[State, str]:
        got = self.motion.holding()
        held = periodic_policy.leave_capture(self.motion, self.m.geo, got)
        if held is None:
            if got:
                self.m.stats.grasp_failures += 1
            self.motion.open()
            return State.PERIODIC_APPROACH, "nothing held: descend again"
        self.m.held = held
        return State.RECENTRE, "captured block is held at an unknown offset: recentre"

    # -- predictive ------------------------------------------------------------------------------

    def _observe_turntable(self) -> tuple[State, str]:
        if self.remaining() < 8.0:
            return State.PARK, "too little time left for an interception"
        n = predictive_policy.observe_turntable(self.motion, self.perceiver, self.m.geo, self.m.corr, self.m.turntable)
        if self.m.turntable.omega is None:
            return State.OBSERVE_TURNTABLE, f"{n} block(s) seen, turntable not tracked yet"
        return State.CHOOSE_TARGET, (f"{n} block(s) seen, omega {self.m.turntable.omega:.4f} rad/s "
                                     f"({self.m.turntable.omega_source})")

    def _choose_target(self) -> tuple[State, str]:
        if self.remaining() < 8.0:
            return State.PARK, "too little time left for an interception"
        # leave the stack first: the retreat takes 0.5-1.5 s, and the interception's timing must
        # start from where the hand really is (chosen at the stack, all 30 interceptions of 9 bench
        # runs arrived 0.4-1.7 s late at the hover pose and were retried: 2-3 s lost each)
        leave_stack(self.motion, self.m.stack)
        q = self.motion.q()
        T0 = self.motion.tcp(q)
        # the arm can be at a hover pose in ~1.2-2 s from anywhere near; add the margin to look
        t_ready = self.now() + 1.4 + 0.8 * float(np.linalg.norm(T0[:2, 3] - self.m.geo.capture_point()[:2]))
        tilt = place_tilt(self.motion, self.m.geo, self.m.stack)
        if tilt is None:
            self.m.stack.full = True
            return State.PARK, f"no hand pose reaches above a {self.m.stack.count}-block stack"
        if self.m.last_descend is not None:  # one interception's descent to the next possible one
            sample = t_ready - self.m.last_descend
            if 8.0 < sample < 40.0:
                self.m.cycle_s = 0.5 * self.m.cycle_s + 0.5 * sample
            self.m.last_descend = None
        t_last = self.duration - predictive_policy.T_END - PLACE_AND_CLEAR_S
        plan = predictive_policy.choose_target(self.motion, self.m.geo, self.m.turntable, t_ready, tilt=tilt,
                                               cycle_s=self.m.cycle_s + CYCLE_MARGIN_S, t_last=t_last)
        if plan is None or plan.t_descend - self.now() > FALLEN_PICK_S:
            # nothing to intercept soon: a fallen block in reach fills the wait
            fallen = self._fallen_next(0, "nothing on the turntable within reach soon: rebuild with a fallen block")
            if fallen is not None:
                return fallen
        if plan is None:
            return State.OBSERVE_TURNTABLE, "no reachable block in the model"
        if plan.t_descend - self.now() > LOOK_FIRST_S and not self._recently_observed():
            return State.OBSERVE_TURNTABLE, f"next known block {plan.name} only in {plan.t_descend - self.now():.1f} s: look"
        if plan.t_descend + predictive_policy.T_END + PLACE_AND_CLEAR_S > self.duration:
            return State.PARK, "the next interception would not be stacked and released before the end"
        self.m.plan = plan
        return State.INTERCEPT, f"{plan.name} in {plan.t_descend - self.now():.1f} s"

    def _recently_observed(self, s: float = 4.0) -> bool:
        """Whether the whole arc was looked at in the last ``s`` bus seconds (a hover look sees only
        the target's neighbourhood and does not count)."""
        return self.now() - self.m.turntable.t_look < s

    def _intercept(self) -> tuple[State, str]:
        if self.m.plan is None:
            return State.CHOOSE_TARGET, "no interception planned"
        plan, self.m.plan = self.m.plan, None
        held, why = predictive_policy.intercept(self.motion, self.perceiver, self.m.geo, self.m.corr, self.m.turntable, plan)
        if held is None:
            self.m.stats.grasp_failures += 1
            self.node.counters.inc("grasp_retries")
            self.m.stats.grasp_retries += 1
            if self.motion.holding():  # e.g. grasped something after all
                self.m.held = HeldBlock(plan.name, "dynamic", np.zeros(3), centred=False)
                return State.PLACE, "unexpectedly holding after a failed interception"
            T = self.motion.tcp()
            if float(T[2, 3]) < float(self.m.geo.turntable_xyz[2]) + 0.1:
                up = T.copy()
                up[2, 3] = float(self.m.geo.turntable_xyz[2]) + 0.15
                self.motion.line(up, velocity_scale=0.6)
            return State.CHOOSE_TARGET if self._fresh_candidates() else State.OBSERVE_TURNTABLE, \
                f"interception of {plan.name} failed ({why}): retry"
        self.m.held = held
        self.m.last_descend = plan.t_descend
        return State.PLACE, f"{held.name} held"

