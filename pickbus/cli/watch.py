"""Watching a running match from the command line: the one loop ``pickbus match`` and ``pickbus
course run`` share.

:func:`watch_match` follows ``match/score`` until the final score, until the sim or the referee has
exited for good (a final score already on its way still counts for 5 s), or until the wall limit;
it prints progress every 10 match s and collects the match events. What a caller adds goes through
:class:`WatchHooks`: a reason to stop before each wait, a look at each score, a progress suffix.
:class:`bridge.sim.scene.SceneVideo` writes the overview camera to an MP4, drawn from the bus.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from pickbus.bus import keys
from pickbus.bus.node import Node
from pickbus.errors import BusTimeout
from pickbus.launch import Stack
from pickbus.v1 import match_pb2
from pickbus.world.config import load_world

if TYPE_CHECKING:   # MuJoCo and OpenGL load only for a match with a video
    from bridge.sim.scene import SceneVideo

__all__ = ["Watched", "WatchHooks", "watch_match", "progress", "match_video"]

def match_video(path: str | None, fps: float, seed: int, teams: list[str], perturb: bool) -> SceneVideo | None:
    """The overview MP4 of a match (``--video``), drawn from the bus in this process (the world of
    ``PICKBUS_WORLD``, else the packaged one); None without a path."""
    if not path:
        return None
    from bridge.sim.scene import SceneVideo

    w = os.environ.get("PICKBUS_WORLD")
    return SceneVideo(path, fps, load_world(Path(w)) if w else load_world(), seed, tuple(teams), perturb)


#: Services whose exit for good ends the match (the sim is never restarted; the referee scores).
MATCH_ENDERS = ("sim-match", "referee")


def progress(msg: str) -> None:
    """One progress line on stderr (stdout keeps the JSON result)."""
    print(msg, file=sys.stderr, flush=True)


@dataclass
class Watched:
    """What watching the match saw: the final score (None if it never came), the match events, the
    live services once the match ran, when every strategy was DONE (match s), the exit codes of
    services stopped early and when (wall monotonic s) the sim or the referee exited for good."""

    final: match_pb2.MatchScore | None = None
    events: list[match_pb2.MatchEvent] = field(default_factory=list)
    live: list[str] = field(default_factory=list)
    finished_at: float | None = None
    early_codes: dict[str, int] = field(default_factory=dict)
    ended_at: float | None = None


class WatchHooks:
    """What a caller adds to :func:`watch_match`; the defaults add nothing."""

    def tick(self) -> str | None:
        """Called before each wait for a score: a reason to stop watching now, or None."""
        return None

    def on_score(self, s: match_pb2.MatchScore, seen: Watched) -> None:
        """Called with every score that is not the final one."""

    def suffix(self) -> str:
        """Text appended to each progress line."""
        return ""


def watch_match(stack: Stack, node: Node, *, limit_s: float, t_wall: float, logs: Path,
                video: SceneVideo | None = None, hooks: WatchHooks | None = None) -> tuple[Watched, str]:
    """Follow the match (see the module doc) from wall monotonic ``t_wall`` for at most ``limit_s``
    wall s. Returns what was seen and why watching ended early ("" when the final score came)."""
    h = hooks or WatchHooks()
    score = node.subscribe(keys.SCORE, match_pb2.MatchScore, queue_size=4)
    events = node.subscribe(keys.MATCH_EVENTS, match_pb2.MatchEvent, queue_size=1024)
    if video is not None:
        video.attach(node)
    seen = Watched()
    last_print = -10.0
    why = ""
    while time.monotonic() - t_wall < limit_s:
        stop = h.tick()
        if stop:
            why = stop
            break
        if seen.ended_at is None:
            ended = [n for n in MATCH_ENDERS if stack.finished(n)]
            if ended:
                seen.ended_at = time.monotonic()
                why = f"{' and '.join(ended)} exited for good"
                progress(f"{why}: the match ends; logs in {logs}")
        elif time.monotonic() - seen.ended_at > 5.0:  # a final score already on its way still counts
            break
        try:
            s = score.recv(timeout_s=1.0)
        except BusTimeout:
            continue
        if not seen.live and s.match_time_s > 0:
            seen.live = node.live_services()
        if s.final:
            seen.final = s
            why = ""
            break
        h.on_score(s, seen)
        if s.match_time_s - last_print >= 10.0:
            last_print = s.match_time_s
            parts = " ".join(f"{ts.team}={ts.score:.0f} ({ts.static_stacked}s+{ts.dynamic_stacked}d)" for ts in s.teams)
            progress(f"t={s.match_time_s:5.1f}s  {parts}  wall={time.monotonic() - t_wall:.0f}s{h.suffix()}")
    else:
        why = why or f"no final score within {limit_s:.0f} wall s"
    seen.events = events.drain()
    # The referee puts its final event and its final score on two keys: the event may arrive just
    # after the score that ended the watch.
    deadline = time.monotonic() + 2.0
    while seen.final is not None and not any(e.kind == "final" for e in seen.events) \
            and time.monotonic() < deadline:
        try:
            seen.events.append(events.recv(timeout_s=max(0.01, deadline - time.monotonic())))
        except BusTimeout:
            break
    return seen, why
