"""``pickbus referee``: live score and final match summary from sim truth (see the package docstring)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from pickbus.bus import keys
from pickbus.bus.transforms import matrix_from_pose
from pickbus.log import kv
from pickbus.service import ServiceRuntime
from services.referee.settings import RefereeSettings
from services.referee.scoring import BlockPose, Excluded, StackedBlock, released_only, score_stack
from pickbus.v1 import match_pb2, perception_pb2, sim_pb2
from pickbus.world.config import load_world

HELP = "Run the referee: score the match from sim truth (value x altitude), detect toppled stacks."


#: the settings this verb reads (``pickbus config``)
SETTINGS = RefereeSettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    RefereeSettings.add_arguments(parser)


#: truths the referee keeps unhandled at most (6.4 s of sim truth at 10 Hz; under lockstep
#: its 0.5 s wait bounds the backlog to 5)
TRUTH_QUEUE = 64


class Referee:
    def __init__(self, rt: ServiceRuntime, cfg: RefereeSettings) -> None:
        self.rt = rt
        self.world = load_world(Path(cfg.world)) if cfg.world else load_world()
        self.teams = list(cfg.teams)
        self.duration = cfg.duration
        self.pub_score = rt.node.publisher(keys.SCORE, match_pb2.MatchScore)
        self.pub_event = rt.node.publisher(keys.MATCH_EVENTS, match_pb2.MatchEvent)
        # the match start, latched (1 Hz bus): a strategy that joins mid-match reads its time left from it
        self.pub_start = rt.node.publisher(keys.MATCH_START, match_pb2.MatchStart)
        self.next_start_pub = 0.0
        # every truth, in order (a stack is scored as it grows and falls; a late one is still scored)
        self.truth = rt.node.subscribe(keys.SIM_TRUTH, sim_pb2.SimTruth, queue_size=TRUTH_QUEUE)
        self.prev: dict[str, dict[str, StackedBlock]] = {t: {} for t in self.teams}
        self.final: match_pb2.MatchScore | None = None
        self.exit_on_final = cfg.exit_on_final

    def _event(self, team: str, kind: str, block: str, msg: str, stamp_ns: int) -> None:
        ev = match_pb2.MatchEvent(team=team, kind=kind, block_id=block, message=msg)
        ev.header.stamp_ns = max(1, stamp_ns)   # the truth's time, whenever it is handled
        self.pub_event.put(ev)
        self.rt.log.info("match event", extra=kv(team=team, kind=kind, block=block, detail=msg))

    def score(self, truth: sim_pb2.SimTruth, final: bool = False) -> match_pb2.MatchScore:
        """The score of ``truth``; with ``final`` only released blocks count (the rest are listed
        in ``TeamScore.excluded`` with the robot bodies they touch)."""
        stamp = truth.header.stamp_ns
        t = stamp * 1e-9
        msg = match_pb2.MatchScore(match_time_s=min(t, self.duration), duration_s=self.duration)
        msg.header.stamp_ns = max(1, stamp)
        fixtures = {f.name: f for f in truth.fixtures}
        poses = [BlockPose(b.block_id, self.world.match.dynamic_value if b.kind == perception_pb2.DYNAMIC
                           else self.world.match.static_value, matrix_from_pose(b.pose)) for b in truth.blocks]
        touching = {b.block_id: list(b.touching) for b in truth.blocks}
        for team in self.teams:
            goal = fixtures.get(f"{team}/goal")
            if goal is None:
                continue
            centre = np.array([goal.pose.position.x, goal.pose.position.y, goal.pose.position.z])
            stack = score_stack(poses, centre, (goal.size.x, goal.size.y), self.world.blocks.edge)
            now = {s.block_id: s for s in stack}
            excluded: list[Excluded] = []
            if final:
                stack, excluded = released_only(stack, touching)
            ts = msg.teams.add(team=team, score=sum(s.points for s in stack))
            for x in excluded:
                ts.excluded.add(block_id=x.block_id, reason=x.reason, altitude_mm=x.altitude_mm)
                self._event(team, "excluded", x.block_id, x.reason, stamp)
            for s in stack:
                ts.blocks.add(block_id=s.block_id, altitude_mm=s.altitude_mm, value=s.value, points=s.points)
                if s.value == self.world.match.dynamic_value:
                    ts.dynamic_stacked += 1
                else:
                    ts.static_stacked += 1
            for bid in now.keys() - self.prev[team].keys():
                self._event(team, "stacked", bid, f"altitude {now[bid].altitude_mm:.0f} mm", stamp)
            lost = self.prev[team].keys() - now.keys()
            if len(lost) >= 2 or any(self.prev[team][b].altitude_mm > self.world.blocks.edge * 1500 for b in lost):
                ts.toppled = True
                self._event(team, "toppled", ",".join(sorted(lost)), f"{len(lost)} block(s) left the stack", stamp)
            for bid in lost if not ts.toppled else ():
                self._event(team, "removed", bid, "block left the stack", stamp)
            self.prev[team] = now
        return msg

    def run(self) -> None:

        next_pub = 0.0
        final_wall = 0.0
        while not self.rt.stop.is_set():
            if self.final is not None and self.exit_on_final and time.monotonic() >= final_wall + 2.0:
                return
            try:
                # under lockstep a truth calls for no barrier step of its own (10 a second, a tenth
                # of a 240 s match's wall time): each is scored by its stamp at the next step
                truth = self.truth.recv(timeout_s=0.5, wake=False)
            except Exception:
                if self.final is not None:
                    self.pub_score.put(self.final)  # latched: late subscribers get the final score
                continue
            t = truth.header.stamp_ns * 1e-9
            if t >= self.next_start_pub:  # the sim's match starts at sim t = 0
                self.pub_start.put(match_pb2.MatchStart(start_ns=0, duration_s=self.duration, started_by="referee"))
                self.next_start_pub = t + 1.0
            if self.final is not None:
                continue
            if t >= self.duration:
                final = self.score(truth, final=True)
                final.final = True
                self.final = final
                final_wall = time.monotonic()
                self.pub_score.put(final)
                self._event("", "final", "", " ".join(f"{s.team}={s.score:.0f}" for s in final.teams),
                            truth.header.stamp_ns)
                self.rt.log.info("final score", extra=kv(
                    **{s.team: round(s.score, 1) for s in final.teams},
                    excluded={s.team: [f"{x.block_id}: {x.reason}" for x in s.excluded] for s in final.teams}))
            elif t >= next_pub:
                self.pub_score.put(self.score(truth))
                next_pub = t + 1.0



def run(args: argparse.Namespace) -> int:
    cfg = RefereeSettings.from_args(args)
    with ServiceRuntime("referee", cfg, needs=["sim"]) as rt:  # the sim's truth
        Referee(rt, cfg).run()
    return 0
