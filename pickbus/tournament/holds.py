"""Who holds the lockstep clock in a tournament match, and so who is to blame when it does not end.

Input: the coordinator's ``lockstep/state`` messages (:class:`pickbus.v1.lockstep_pb2.LockstepState`,
about one a wall second) with the wall time (monotonic s) each arrived at. A side holds the clock
while its participant (``strategy-<team>``) is ``busy at this tick``: computing, not waiting on the
bus clock or a message, or not yet scheduled to say so. Output: per participant the wall seconds
the clock waited for it (:attr:`ClockHolds.held_s`: the intervals between two states that both
found it busy, so a sampled estimate), how often the coordinator dropped a side from the barrier, a
hang (one tick held past ``hang_timeout`` wall s: :attr:`ClockHolds.hangs`), and
:meth:`ClockHolds.blame`: the sides at fault for a match that hit its wall timeout. A side is blamed
when the clock waited for it at least a third of the match's wall time, at least half as long as
for the other side and at least twice as long as for any of pickbus's own participants (on a
loaded machine every participant is slow to answer: then nobody on the field made the match slow,
pickbus or the machine did, and the match is void).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pickbus.v1 import lockstep_pb2

__all__ = ["ClockHolds", "BUSY", "BLAME_SHARE"]

#: The coordinator's ``holding_for`` of a participant that is computing at this tick.
BUSY = "busy at this tick"
#: The share of a match's wall time a side must have held the clock to be blamed for its timeout.
BLAME_SHARE = 1.0 / 3.0


@dataclass
class ClockHolds:
    """Clock holding of the sides ``teams`` (participants ``strategy-<team>``); see the module doc."""

    hang_timeout: float
    teams: tuple[str, ...] = ("red", "blue")
    #: team -> (tick ns, since wall s, why): the tick it holds the clock on now
    holding: dict[str, tuple[int, float, str]] = field(default_factory=dict)
    #: participant -> wall s the clock waited for it in all (a side by its team, the others by name)
    held_s: dict[str, float] = field(default_factory=dict)
    dropped: dict[str, int] = field(default_factory=dict)
    hangs: dict[str, str] = field(default_factory=dict)
    _last: float | None = None
    _busy: set[str] = field(default_factory=set)   # pickbus's participants busy at the previous state

    def on_state(self, m: lockstep_pb2.LockstepState, now: float) -> None:
        """One ``lockstep/state`` message, received at wall ``now`` (monotonic s)."""
        since_last = 0.0 if self._last is None else max(0.0, now - self._last)
        self._last = now
        for p in m.participants:
            team = p.participant.removeprefix("strategy-")
            if team not in self.teams or not p.participant.startswith("strategy-"):
                if p.holding_for == BUSY and p.participant in self._busy:
                    self.held_s[p.participant] = self.held_s.get(p.participant, 0.0) + since_last
                self._busy.discard(p.participant)
                if p.holding_for == BUSY:
                    self._busy.add(p.participant)
                continue
            self.dropped[team] = int(p.dropped)
            held = self.holding.get(team)
            if p.holding_for != BUSY:   # (a reply on its way: the answerer holds it)
                self.holding.pop(team, None)
                continue
            if held is not None:   # busy at the previous state too: the interval was its
                self.held_s[team] = self.held_s.get(team, 0.0) + since_last
            if held is None or held[0] != m.tick_ns:
                self.holding[team] = (m.tick_ns, now, p.holding_for)
        self.check(now)

    def check(self, now: float) -> None:
        """Record a hang of every side holding one tick past ``hang_timeout`` (at time 0 too: time never
        started)."""
        for t, (tick_ns, since, why) in self.holding.items():
            held = now - since
            if held > self.hang_timeout and t not in self.hangs:
                self.hangs[t] = (f"hung: held the lockstep clock {held:.0f} wall s at t={tick_ns * 1e-9:.1f} s "
                                 f"({why}; --hang-timeout {self.hang_timeout:.0f})")

    def blame(self, wall_s: float) -> dict[str, str]:
        """The sides at fault for a match that did not end within ``wall_s`` wall s, each with why."""
        sides = max((self.held_s.get(t, 0.0) for t in self.teams), default=0.0)
        ours = max((v for k, v in self.held_s.items() if k not in self.teams), default=0.0)
        out: dict[str, str] = {}
        for t in self.teams:
            held = self.held_s.get(t, 0.0)
            if held >= BLAME_SHARE * wall_s and held >= 0.5 * sides and held >= 2.0 * ours:
                out[t] = (f"the clock waited for it {held:.0f} of the match's {wall_s:.0f} wall s "
                          f"(for pickbus's slowest service {ours:.0f} s)")
        return out
