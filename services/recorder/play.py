"""``pickbus play FILE.mcap``: replay a recording onto the bus (the CLI verb; the replay itself,
its timing, latched keys, ``--replace`` and ``--clock``: :mod:`.player`; the player's own arm
lease in the commands it plays, ``--no-lease``: :mod:`.play_lease`).

Exit codes: 0 played, 2 a bad file or nothing to play, 3 an arm's lease refused (another client
holds it, or it is reserved: ``--no-lease`` plays the commands as recorded). ``--json`` prints one
line at the end: messages published, and for the arm commands ``replay_relayed_lease`` (commands
played with the player's lease instead of the recorded one) and the bridge's answers to them.

A progress bar goes to stderr when it is a terminal (else a log line every 5 s).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import threading
import time
from pathlib import Path

from pickbus.log import kv
from pickbus.service import ServiceRuntime
from services.recorder.play_follow import NoClockError
from services.recorder.play_lockstep import LockstepJoinError
from services.recorder.play_lease import ReplayLeaseError
from services.recorder.player import Player, PlayOptions, PlayStats
from services.recorder.play_timing import set_timer_slack
from services.recorder.progress import Progress
from services.recorder.settings import PlaySettings, parse_rate
from pickbus.v1 import common_pb2

__all__ = ["HELP", "add_arguments", "options_from_args", "run", "parse_rate", "summary"]

HELP = "Replay an MCAP recording onto the bus (original timing x --rate, --clock, --replace SERVICE)."


#: the settings this verb reads (``pickbus config``)
SETTINGS = PlaySettings


def add_arguments(parser: argparse.ArgumentParser) -> None:
    PlaySettings.add_arguments(parser)


def options_from_args(args: PlaySettings) -> PlayOptions:
    return PlayOptions(
        file=Path(args.file), rate=args.rate, loop=args.loop, topics=tuple(args.topics), start_s=args.start,
        end_s=args.end, clock=args.clock, clock_hz=args.clock_hz, replace=tuple(args.replace),
        latched=tuple(args.latched), latch_period_s=args.latch_period,
        progress="none" if args.no_progress else ("bar" if args.progress_bar else "auto"), delay_s=args.delay,
        cell=args.cell or None, realtime=args.realtime, lease=args.lease,
        drain_s=args.drain, follow_clock=args.follow_clock, after_arrivals=args.after_arrivals,
        arrival_timeout_s=args.arrival_timeout, lockstep=tuple(args.lockstep), lockstep_grace_s=args.lockstep_grace)


def summary(st: PlayStats, wall_s: float) -> dict[str, object]:
    """The ``--json`` line: what was published and, for arm commands, the lease relayed and the answers."""
    out: dict[str, object] = {"published": st.published, "loops": st.loops, "wall_s": round(wall_s, 2),
                              "late_p99_ms": round(st.lateness_ms(99), 3)}
    out.update(st.lease.as_dict() if st.lease is not None else {"replay_relayed_lease": 0})
    if st.lockstep is not None:
        out["lockstep"] = st.lockstep
    if st.arrivals is not None:
        out.update(st.arrivals)
    return out


def run(ns: argparse.Namespace) -> int:
    from pickbus.log import setup_logging

    args = PlaySettings.from_args(ns)
    setup_logging("player", args.log_level, args.log_format)
    opts = options_from_args(args)
    import logging

    log = logging.getLogger("pickbus.player")
    try:
        player = Player(opts, log)
    except (OSError, ValueError) as exc:
        print(f"pickbus play: error: {exc}", file=sys.stderr)
        return 2
    try:
        counts = player.counts()
        if args.dry_run:
            for topic, n in sorted(counts.items()):
                print(f"play   {n:8d}  {topic} -> {player.remap(topic)}")
            for topic, why in sorted(player.skipped.items()):
                print(f"skip            {topic}: {why}")
            return 0
        if not player.selected:
            print("pickbus play: error: nothing to replay (check --topics / --replace)", file=sys.stderr)
            return 2
        args = dataclasses.replace(args, cell=player.cell)
        sys.setswitchinterval(0.0005)
        set_timer_slack()
        replaced = sorted(t for t, why in player.skipped.items() if why.startswith("replaced"))

        def status() -> common_pb2.ServiceStatus:
            st = player.stats
            ls = st.lease
            return rt.node.status_message(phase="playing", extra=[
                ("published", st.published), ("loops", st.loops), ("latched_republished", st.latched_republished),
                ("replaced_keys", len(replaced)), ("replay_relayed_lease", ls.relayed_lease if ls else 0),
                ("replay_commands_accepted", ls.accepted if ls else 0),
                ("replay_commands_refused", sum(ls.refused.values()) if ls else 0)])

        rt = ServiceRuntime("player", args, clock=False, status_fn=status)
        try:
            rt.log.info("play", extra=kv(file=str(opts.file), cell=player.cell, recorded_cell=player.recorded_cell,
                                         rate=opts.rate or "max", start_s=opts.start_s, end_s=opts.end_s,
                                         channels=len(player.selected), replaced=replaced,
                                         clock="synthesised" if player.synth_clock else ("recorded" if opts.clock else "off")))
            def stop_on_signal() -> None:
                rt.stop.wait()
                player.stop()

            stopper = threading.Thread(target=stop_on_signal, daemon=True)
            stopper.start()
            progress = None if opts.progress == "none" else Progress(opts.progress, opts.rate, rt.log)
            t0 = time.monotonic()
            try:
                st = player.run(rt.node, progress)
            except ReplayLeaseError as exc:
                rt.log.error("replay lease refused", extra=kv(code=exc.code, reason=exc.message))
                print(f"pickbus play: error: no lease: {exc}", file=sys.stderr)
                return 3
            except (NoClockError, LockstepJoinError) as exc:
                print(f"pickbus play: error: {exc}", file=sys.stderr)
                return 2
            wall = time.monotonic() - t0
            rt.log.info("played", extra=kv(published=st.published, mb=round(st.bytes / 1e6, 1), loops=st.loops,
                                           wall_s=round(wall, 2), late_p50_ms=round(st.lateness_ms(50), 3),
                                           late_p99_ms=round(st.lateness_ms(99), 3),
                                           latched_republished=st.latched_republished,
                                           **(st.lease.as_dict() if st.lease is not None else {})))
            if args.json:
                print(json.dumps(summary(st, wall)), flush=True)
        finally:
            rt.close()
    finally:
        player.close()
    return 0
