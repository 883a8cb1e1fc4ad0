"""The player: replay an MCAP recording onto a Zenoh session (``pickbus play``, :mod:`.play`).

Messages are published raw, with the recorded Zenoh encoding (``application/protobuf;<type>``),
so typed subscribers accept them, and with their recorded headers (seq, stamps) untouched. The
replay follows the recorded log times: message *i* goes out at ``start + (log_i - log_0) / rate``
on the wall clock (``--rate 0`` or ``max``: as fast as the bus takes them; congestion control BLOCK
everywhere, so nothing is dropped). A reader child process decompresses ahead (so decompression
never holds this process's GIL) into a bounded queue of up to 256 MB; the
publishing thread sleeps until each deadline (timer slack 1 us, a short spin for the last 150 us;
``--realtime``: SCHED_FIFO for that thread) and publishes express (no batching).

* ``--topics GLOB...``: only keys matching a glob (``*`` = one chunk, ``**`` = any; a glob not
  starting with ``pickbus/`` means ``pickbus/*/<glob>``).
* ``--start S`` / ``--end E``: the window, in seconds from the first recorded message.
* ``--clock``: publish the bus clock from the recording: the recorded ``pickbus/<cell>/clock``
  messages are replayed in place, or, if the file has none, a Clock carrying the recording's log
  time is published at ``--clock-hz``. Without ``--clock`` the recorded clock is not replayed.
* ``--replace SERVICE...``: do not replay keys whose service chunk (``pickbus/<cell>/<service>/...``)
  is one of these (or an instance of one: ``perception-red`` for ``perception``, e.g. its status),
  so a live instance of that service can produce them from the replayed inputs.
* Latched keys (channel metadata ``latched=true``, set by the recorder from its ``--latched``
  globs, or a ``--latched`` glob here): the player keeps the latest value of each, publishes the last
  one recorded before ``--start`` at the start, re-publishes the latest every ``--latch-period`` s
  (so a subscriber that joins late gets it within that period), and answers Zenoh queries on those
  keys with the latest value (``session.get(key)`` gets it at once).
* The target cell is ``--cell`` / ``PICKBUS_CELL`` if given, else the recorded cell: the second
  chunk of every key is rewritten to it.
* Arm commands (``robot/<arm>/joint_target``, ``joint_trajectory``, ``joint_stream``, ``stop``,
  ``gripper_command``, ``recover``): the recorded ones carry the recorded client's lease, which no
  live bridge honours, so the player takes each commanded arm's lease under its own identity before
  the first message, plays every command with the lease it holds instead of the recorded one
  (``relayed_lease``; the file is unchanged), counts the bridge's answers, and releases the lease at
  the end (:mod:`.play_lease`). ``--no-lease``: the commands go out exactly as recorded.
* ``--follow-clock``: deadlines on the live bus clock (a sim's time) instead of the wall clock, so a
  sim that runs slower than the replay's pace gets no command early (:mod:`.play_follow`).
* ``--after-arrivals``: an arm's next motion waits until the one before it has ended on the live
  bridge, as the recorded client waited; then it keeps its recorded delay (:mod:`.play_arrivals`).
* ``--lockstep SERVICE...``: the player coordinates lockstep time for these services (a re-run
  against the recording): bus time is the recording's, and each message waits until they are
  done with it (:mod:`.play_lockstep`).

A progress bar goes to stderr when it is a terminal (else a log line every 5 s).
"""

from __future__ import annotations

import collections
import fnmatch
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from mcap.records import Channel

from pickbus.bus import keys
from pickbus.bus.endpoints import undeclare_all
from pickbus.bus.wire import parse_encoding
from pickbus.mcap.channels import DEFAULT_LATCHED, is_derived, is_latched, matches_any
from pickbus.mcap.reader import Recording
from bridge.sim.lockstep import GRACE_S
from services.recorder.play_arrivals import ArrivalGate, plan_arrivals
from services.recorder.play_follow import ClockFollower
from services.recorder.play_lockstep import LockstepJoinError, LockstepPlay, header_stamp_ns
from services.recorder.play_lease import LeaseStats, ReplayLease
from services.recorder.play_reader import read_ahead
from services.recorder.play_timing import SPIN_NS, realtime_thread
from services.recorder.progress import Progress
from pickbus.v1 import common_pb2

__all__ = ["Player", "PlayOptions", "PlayStats", "glob_match"]


def glob_match(key: str, pattern: str) -> bool:
    """Zenoh-style glob: ``*`` matches one chunk, ``**`` any number of chunks; a pattern that does
    not start with ``pickbus/`` is taken relative to the cell (``pickbus/*/<pattern>``)."""
    if not pattern.startswith("pickbus/") and not pattern.startswith("**"):
        pattern = "pickbus/*/" + pattern
    try:
        return bool(zenoh.KeyExpr(pattern).includes(zenoh.KeyExpr(key)))
    except Exception:
        return fnmatch.fnmatchcase(key, pattern)


@dataclass
class PlayOptions:
    """Everything the player needs (built from flags by :func:`.play.options_from_args`)."""

    file: Path
    rate: float = 1.0
    loop: bool = False
    topics: tuple[str, ...] = ()
    start_s: float = 0.0
    end_s: float | None = None
    clock: bool = False
    clock_hz: float = 100.0
    replace: tuple[str, ...] = ()
    latched: tuple[str, ...] = DEFAULT_LATCHED
    latch_period_s: float = 1.0
    progress: str = "auto"
    delay_s: float = 0.5
    cell: str | None = None
    realtime: bool = False
    lease: bool = True        # take the arms' leases and relay them in the commands (see .play_lease)
    drain_s: float = 5.0      # at the end, wall s to wait for the bridge's answers before releasing
    follow_clock: bool = False   # deadlines on the live bus clock (a sim's), not the wall (see .play_follow)
    after_arrivals: bool = False   # a motion waits for its predecessor's live end (see .play_arrivals)
    arrival_timeout_s: float = 30.0   # wall s a motion waits for that end at most
    lockstep: tuple[str, ...] = ()   # the player coordinates lockstep time for these services (see .play_lockstep)
    lockstep_grace_s: float = GRACE_S   # wall s a silent participant holds the replay before it is dropped
    lockstep_join_s: float = 60.0       # wall s the participants have to join before the first message


@dataclass
class PlayStats:
    """What a replay did: messages and bytes published, passes, latched re-publications, and the
    lateness of each message against its deadline (ns, the last 200 000)."""

    published: int = 0
    bytes: int = 0
    loops: int = 0
    latched_republished: int = 0
    late_ns: collections.deque[int] = field(default_factory=lambda: collections.deque(maxlen=200_000))
    per_topic: collections.Counter[str] = field(default_factory=collections.Counter)
    lease: LeaseStats | None = None   # the player's own lease, when it commanded an arm
    lockstep: dict[str, object] | None = None   # the barrier's summary, under --lockstep
    arrivals: dict[str, object] | None = None   # the waits for live arrivals, under --after-arrivals

    def lateness_ms(self, p: float) -> float:
        if not self.late_ns:
            return 0.0
        s = sorted(self.late_ns)
        return s[min(len(s) - 1, int(p / 100 * len(s)))] / 1e6


@dataclass
class _Out:
    topic: str          # remapped key
    encoding: str
    pub: Any            # zenoh.Publisher
    latched: bool
    type_name: str = ""   # full protobuf type name (from the encoding)


class Player:
    """Plans and runs a replay on a Zenoh session (see the module docstring)."""

    def __init__(self, opts: PlayOptions, log: Any) -> None:
        self.opts = opts
        self.log = log
        self.stats = PlayStats()
        self.recording = Recording(opts.file)
        self.summary = summary = self.recording.summary
        self.metadata = self.recording.metadata
        self.recorded_cell = self.recording.recorded_cell()
        self.cell = opts.cell or self.recorded_cell or "default"
        st = self.recording.statistics
        self.t_first = st.message_start_time
        self.t_last = st.message_end_time
        self.lo = self.t_first + int(opts.start_s * 1e9)
        self.hi = self.t_last if opts.end_s is None else min(self.t_last, self.t_first + int(opts.end_s * 1e9))
        self.selected: dict[int, Channel] = {}
        self.skipped: dict[str, str] = {}
        self.clock_channel: int | None = None
        for cid, ch in sorted(summary.channels.items()):
            why = self._skip_reason(ch)
            if why:
                self.skipped[ch.topic] = why
            else:
                self.selected[cid] = ch
            if self._is_clock(ch.topic):
                self.clock_channel = cid
        self.synth_clock = opts.clock and self.clock_channel is None
        self.outs: dict[int, _Out] = {}
        self.latest: dict[int, bytes] = {}
        self._queryables: list[Any] = []
        self._stop = threading.Event()
        self.relay: ReplayLease | None = None
        self.follow: ClockFollower | None = None
        self.lock: LockstepPlay | None = None
        self.gate: ArrivalGate | None = None
        if opts.after_arrivals and (opts.lockstep or opts.follow_clock):
            raise ValueError("--after-arrivals paces a wall-clock replay; under --lockstep or --follow-clock "
                             "bus time orders it already: drop one")
        if opts.lockstep:
            clash = [f for f, on in (("--clock", opts.clock), ("--follow-clock", opts.follow_clock),
                                     ("--loop", opts.loop)) if on]
            if clash:
                raise ValueError(f"--lockstep sets the bus time from the recording, once through: "
                                 f"drop {', '.join(clash)}")

    # -- planning ----------------------------------------------------------------------------------
    def _is_clock(self, topic: str) -> bool:
        p = keys.split_key(topic)
        return p is not None and topic == keys.CLOCK.expr(p.cell)

    def remap(self, topic: str) -> str:
        """A recorded key in the target cell."""
        return keys.in_cell(topic, self.cell)

    def _skip_reason(self, ch: Channel) -> str:
        if is_derived(ch.metadata) or ch.topic.startswith("foxglove/"):
            return "derived"
        p = keys.split_key(ch.topic)
        if p is None:
            return "not a bus key"
        if self._is_clock(ch.topic):
            return "" if self.opts.clock else "clock (use --clock)"
        svc = p.service
        if self.opts.lockstep and svc == "lockstep":
            return "lockstep protocol (under --lockstep the player coordinates)"
        for r in self.opts.replace:
            if svc == r or svc.startswith(r + "-"):  # perception, and instances perception-red, ...
                return f"replaced ({svc})"
        if self.opts.topics and not any(glob_match(ch.topic, g) or glob_match(self.remap(ch.topic), g)
                                        for g in self.opts.topics):
            return "not in --topics"
        return ""

    def _is_latched(self, ch: Channel) -> bool:
        return is_latched(ch.metadata) or matches_any(ch.topic, self.opts.latched) or \
            matches_any(self.remap(ch.topic), self.opts.latched)

    def counts(self) -> dict[str, int]:
        """Messages to replay per recorded key."""
        return {ch.topic: self.recording.count(cid) for cid, ch in self.selected.items()}

    # -- bus endpoints -----------------------------------------------------------------------------
    def declare(self, session: zenoh.Session) -> None:
        for cid, ch in self.selected.items():
            topic = self.remap(ch.topic)
            enc = self.recording.encoding(ch)
            pub = session.declare_publisher(topic, encoding=zenoh.Encoding(enc),
                                            congestion_control=zenoh.CongestionControl.BLOCK,
                                            express=True)  # no batching delay: timing first
            out = _Out(topic, enc, pub, self._is_latched(ch), parse_encoding(enc)[1])
            self.outs[cid] = out
            if out.latched:
                self._queryables.append(session.declare_queryable(topic, self._answer(cid)))

    def _answer(self, cid: int) -> Any:
        def on_query(q: zenoh.Query) -> None:
            data = self.latest.get(cid)
            if data is not None:
                out = self.outs[cid]
                q.reply(out.topic, data, encoding=zenoh.Encoding(out.encoding))
        return on_query

    def undeclare(self) -> None:
        undeclare_all(self._queryables)
        undeclare_all(o.pub for o in self.outs.values())

    def close(self) -> None:
        self.recording.close()

    # -- running -----------------------------------------------------------------------------------
    def _prime_latched(self) -> None:
        """The last recorded value before the window of every latched key, published at start."""
        latched = {cid for cid, o in self.outs.items() if o.latched}
        if not latched or self.lo <= self.t_first:
            return
        for cid, _t, data in self.recording.messages(self.t_first, self.lo - 1, latched):
            self.latest[cid] = data
        for cid, data in self.latest.items():
            self.outs[cid].pub.put(data)

    def _latch_loop(self) -> None:
        period = self.opts.latch_period_s
        while not self._stop.wait(period):
            for cid, data in list(self.latest.items()):
                try:
                    self.outs[cid].pub.put(data)
                    self.stats.latched_republished += 1
                except Exception:
                    pass

    def _reader(self, q: collections.deque[tuple[int, int, bytes] | None], cond: threading.Condition,
                budget: list[int]) -> None:
        """Feed the queue from a reader child process (decompression and record parsing hold the GIL
        for milliseconds; in another process they cannot delay the publishing thread)."""
        read_ahead(self.opts.file, self.lo, self.hi, list(self.outs), q, cond, budget, self._stop, self.log)

    def _clock_loop(self, pub: Any, cursor: list[int]) -> None:
        period = 1.0 / max(1.0, self.opts.clock_hz)
        rate = self.opts.rate
        while not self._stop.wait(period):
            t = cursor[0]
            if t:
                msg = common_pb2.Clock(sim_time_ns=t, real_time_factor=rate or 0.0)
                msg.header.stamp_ns = t
                pub.put(msg)

    def stop(self) -> None:
        self._stop.set()
        if self.gate is not None:
            self.gate.interrupt()

    def run_once(self, progress: "Progress | None", clock_pub: Any = None) -> bool:
        """One pass over the window; False if stopped."""
        q: collections.deque[tuple[int, int, bytes] | None] = collections.deque()
        cond = threading.Condition()
        budget = [0]
        if self.gate is not None:
            self.gate.new_pass()
        reader = threading.Thread(target=self._reader, args=(q, cond, budget), name="play-reader", daemon=True)
        reader.start()
        cursor = [self.lo]
        ct = None
        if clock_pub is not None:
            ct = threading.Thread(target=self._clock_loop, args=(clock_pub, cursor), name="play-clock", daemon=True)
            ct.start()
        rate = self.opts.rate
        if self.opts.realtime and rate > 0:
            realtime_thread(self.log)
        wall0 = 0  # anchored when the first message is ready: reader start-up is not lateness
        lo = self.lo
        stats = self.stats
        outs = self.outs
        relay = self.relay
        follow = self.follow
        lock = self.lock
        perf = time.perf_counter_ns
        try:
            # prefill: let the reader get ahead (1 s of log time, 96 MB or the end) before the clock starts
            deadline = time.monotonic() + 10.0
            with cond:
                while not self._stop.is_set() and time.monotonic() < deadline:
                    if q and (q[-1] is None or budget[0] >= 96 * 1024 * 1024 or
                              q[-1][1] - q[0][1] >= 1_000_000_000 * max(rate, 1.0)):  # type: ignore[index]
                        break
                    cond.wait(0.05)
            while not self._stop.is_set():
                with cond:
                    while not q:
                        cond.wait(0.1)
                        if self._stop.is_set():
                            return False
                    item = q.popleft()
                    if item is not None:
                        budget[0] -= len(item[2])
                    cond.notify_all()
                if item is None:
                    return True
                cid, t, data = item
                if relay is not None and relay.handles(cid):
                    data = relay.rewrite(cid, data)   # the player's lease, not the recorded one
                out = outs[cid]
                if lock is not None:   # lockstep: bus time is the recorded one; no wall pacing
                    lock.before(t, header_stamp_ns(out.type_name, data), self._stop)
                elif follow is not None and rate > 0:   # --follow-clock: deadlines on the live bus clock
                    if not wall0:
                        wall0 = 1
                        follow.anchor()
                    if not follow.wait_until(int((t - lo) / rate), self._stop):
                        return False
                else:
                    if not wall0:
                        wall0 = perf() - int(max(0, t - lo) / rate if rate > 0 else 0)
                    if self.gate is not None:   # --after-arrivals: later if the motion before ended late
                        wall0 += self.gate.hold(cid, t, wall0 + int((t - lo) / rate) if rate > 0 else None)
                    if rate > 0:
                        target = wall0 + int((t - lo) / rate)
                        while True:
                            d = target - perf()
                            if d <= 0:
                                break
                            if d > SPIN_NS:
                                if self._stop.wait(min((d - SPIN_NS) / 1e9, 0.2)):
                                    return False
                        stats.late_ns.append(perf() - target)
                out.pub.put(data)
                if self.gate is not None:
                    self.gate.sent(cid, t)
                if lock is not None:
                    lock.after(out.topic, self._stop)
                cursor[0] = t
                if out.latched:
                    self.latest[cid] = data
                stats.published += 1
                stats.bytes += len(data)
                stats.per_topic[out.topic] += 1
                if progress is not None:
                    progress.update(t)
            return False
        finally:
            if ct is not None:
                cursor[0] = 0
            self._stop_reader(reader, q, cond)

    def _stop_reader(self, reader: threading.Thread, q: Any, cond: threading.Condition) -> None:
        if reader.is_alive():
            stop_was = self._stop.is_set()
            self._stop.set()
            with cond:
                cond.notify_all()
            reader.join(5.0)
            if not stop_was:
                self._stop.clear()

    def command_channels(self) -> dict[int, tuple[str, str]]:
        """Every declared channel: id -> (remapped key, full type name); the relay picks the commands."""
        return {cid: (o.topic, parse_encoding(o.encoding)[1]) for cid, o in self.outs.items()}

    def run(self, node: Any, progress: "Progress | None") -> PlayStats:
        """Declare, take the commanded arms' leases (unless ``lease=False``; ReplayLeaseError when
        refused), wait ``delay_s``, play (looping if asked), wait for the answers, release, undeclare."""
        self.declare(node.session)
        if self.opts.follow_clock:
            self.follow = ClockFollower(node)
            try:
                self.follow.wait_first(30.0, self._stop)
            except Exception:
                self.follow.close()
                self.undeclare()
                raise
        if self.opts.lease:
            relay = ReplayLease(node, self.command_channels(), drain_s=self.opts.drain_s)
            if relay.arms:
                self.relay = relay
                self.stats.lease = relay.stats
                try:
                    relay.acquire()
                except Exception:
                    relay.close()
                    self.undeclare()
                    raise
            else:
                relay.close()
        if self.opts.after_arrivals:
            plan = plan_arrivals(self.recording, list(self.outs), self.lo, self.hi)
            if plan.motions:
                self.gate = ArrivalGate(node, plan, self.opts.arrival_timeout_s, self.opts.rate)
        clock_pub = None
        if self.synth_clock:
            clock_pub = node.publisher(keys.CLOCK, common_pb2.Clock)  # (the node is in the target cell)
        if self.opts.lockstep:
            self.lock = LockstepPlay(node, self.opts.lockstep, self.opts.lockstep_grace_s)
            if not self.lock.join(self._stop, self.opts.lockstep_join_s):
                self.undeclare()
                raise LockstepJoinError(f"--lockstep: the participants never joined within {self.opts.lockstep_join_s:g} "
                                   f"wall s: {', '.join(self.opts.lockstep)} (each with PICKBUS_CLOCK=lockstep and "
                                   f"its name in PICKBUS_LOCKSTEP_PARTICIPANTS)")
        latch = None
        if any(o.latched for o in self.outs.values()) and self.opts.latch_period_s > 0:
            latch = threading.Thread(target=self._latch_loop, name="play-latch", daemon=True)
            latch.start()
        try:
            if self._stop.wait(self.opts.delay_s):
                return self.stats
            self._prime_latched()
            while True:
                if progress is not None:
                    progress.begin(self.lo, self.hi, self.stats.loops)
                done = self.run_once(progress, clock_pub)
                if progress is not None:
                    progress.end()
                if not done:
                    break
                self.stats.loops += 1
                if not self.opts.loop:
                    break
            if self.lock is not None:
                self.stats.lockstep = self.lock.finish(self._stop)
        finally:
            self._stop.set()
            if self.follow is not None:
                self.follow.close()
            if self.gate is not None:
                self.stats.arrivals = self.gate.stats()
                self.gate.close()
            if self.relay is not None:
                self.relay.drain()
                self.relay.release()
                self.relay.close()
            self.undeclare()
        return self.stats
