"""The fuzzing campaign over a :class:`~pickbus.testing.fuzz.FuzzCell`: :func:`run_fuzz`.

Hypothesis draws the cases (:mod:`pickbus.testing.fuzz_payloads`) for every target of the cell (its
subscribed keys and queryables, :func:`pickbus.testing.fuzz.targets`); a driver sends them in
batches, classifies each payload as the receiving node will (``ok`` or its reject code), checks the
replies of the queries and, between batches, the consumers' ``ServiceStatus`` counters, the
services' liveliness and the arm's limits (:class:`~pickbus.testing.fuzz.SafetyMonitor`). The
verdicts are the :class:`~pickbus.testing.fuzz.FuzzReport` (see :mod:`pickbus.testing.fuzz`).
"""

from __future__ import annotations

import itertools
import math
import os
import time
from typing import Any, Callable, Sequence

import zenoh
from google.protobuf.message import Message
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import seed as hyp_seed
from hypothesis import strategies as st

from pickbus.bus import keys
from pickbus.bus.codec import DecodeFailure, decode
from pickbus.bus.node import Node
from pickbus.errors import BusError
from pickbus.testing.fuzz import (CRASH_COUNTERS, FUZZ_ATTACHMENT, REJECT_CODES, ROW_KINDS, FuzzCell, FuzzReport, Results,
                                  SafetyMonitor, Statuses, Target, targets)
from pickbus.testing.fuzz_payloads import Case, case_strategy, pickbus_types
from pickbus.v1 import robot_pb2

__all__ = ["run_fuzz", "fuzz_counts"]


def _classify(payload: bytes, encoding: str, cls: type[Message]) -> tuple[str, Message | None]:
    """What the receiving node will do with a sample: ``("ok", msg)`` or ``(reject code, None)``."""
    try:
        return "ok", decode(payload, encoding, cls)
    except DecodeFailure as exc:
        return exc.code, None


def _non_finite(msg: Message) -> bool:
    """True if any float field anywhere in ``msg`` is NaN or infinite."""
    for fd, value in msg.ListFields():
        vals = value if fd.is_repeated else [value]
        for v in vals:
            if isinstance(v, Message):
                if _non_finite(v):
                    return True
            elif isinstance(v, float) and not math.isfinite(v):
                return True
    return False


def _reply_code(reply: Message) -> str:
    """A typed reply's verdict: ``ok`` or its error code's name."""
    names = reply.DESCRIPTOR.fields_by_name
    if "code" in names and names["code"].enum_type is not None:
        code = int(getattr(reply, "code"))
        if code != 0:
            return str(names["code"].enum_type.values_by_number[code].name) if code in \
                names["code"].enum_type.values_by_number else f"code_{code}"
        if "ok" not in names and "granted" not in names:
            return "ok"
    for flag in ("ok", "granted"):
        if flag in names:
            return "ok" if getattr(reply, flag) else f"not_{flag}"
    return "ok"


class _Driver:
    """Sends cases and keeps the books (one per :func:`run_fuzz`)."""

    def __init__(self, cell: FuzzCell, node: Node, tgts: list[Target], query_timeout_s: float) -> None:
        self.cell = cell
        self.node = node
        self.targets = tgts
        self.query_timeout_s = query_timeout_s
        self.inputs = 0
        self.examples = 0
        self.per_target: dict[str, int] = {}
        self.per_kind: dict[str, int] = {}
        self.rejects: dict[str, dict[str, int]] = {}
        self.expected: dict[str, dict[str, int]] = {}
        self.unanswered: list[str] = []
        self.ok_on_non_finite: list[str] = []
        #: (arm, command id, target name (kind)) of every decodable command sent, in order
        self.cids: list[tuple[str, int, str]] = []
        self.cids_checked = 0
        self._ids = itertools.count(2**62)
        self.leases: dict[str, str] = {}
        self.results = {a: Results(node, a) for a in cell.arms}

    def next_id(self) -> int:
        return next(self._ids)

    def lease_of(self, arm: str | None) -> Callable[[], str]:
        """The lease id of ``arm`` as the case strategies read it ("" for none)."""
        def lease() -> str:
            return self.leases.get(arm or "", "")
        return lease

    def take_leases(self) -> None:
        """Take each arm's lease over (as this node's service), so fuzzed commands reach the limit checks."""
        for arm in self.cell.arms:
            req = robot_pb2.LeaseRequest(action=robot_pb2.LeaseRequest.TAKEOVER, holder=self.node.service)
            try:
                rep = self.node.query(keys.LEASE, req, robot_pb2.LeaseReply, arm=arm, timeout_s=5.0)
            except BusError:
                continue  # a bridge without a lease takes commands without one
            self.leases[arm] = rep.lease_id if rep.granted else ""

    def release_leases(self) -> None:
        for arm, lease in self.leases.items():
            if not lease:
                continue
            req = robot_pb2.LeaseRequest(action=robot_pb2.LeaseRequest.RELEASE, holder=self.node.service)
            try:
                self.node.query(keys.LEASE, req, robot_pb2.LeaseReply, arm=arm, timeout_s=5.0)
            except BusError:
                pass

    def _bump(self, book: dict[str, dict[str, int]], a: str, b: str, n: int = 1) -> None:
        row = book.setdefault(a, {})
        row[b] = row.get(b, 0) + n

    def send(self, t: Target, case: Case) -> None:
        self.examples += 1
        self.per_kind[case.kind] = self.per_kind.get(case.kind, 0) + 1
        for payload, enc in case.samples:
            self.inputs += 1
            self.per_target[t.name] = self.per_target.get(t.name, 0) + 1
            encoding = zenoh.Encoding(enc)
            code, msg = _classify(payload, str(encoding), t.cls)
            if code != "ok":
                self._bump(self.rejects, t.name, code)
                for c in t.consumers:
                    self._bump(self.expected, c, code)
            if t.kind == "query":
                self._query(t, payload, encoding, code, msg)
                continue
            # BLOCK, not Zenoh's default DROP: a sample the router dropped would be an uncounted reject
            self.node.session.put(t.key, payload, encoding=encoding, attachment=FUZZ_ATTACHMENT,
                                  congestion_control=zenoh.CongestionControl.BLOCK)
            if msg is not None and t.kind == "sub" and t.arm is not None and \
                    "command_id" in msg.DESCRIPTOR.fields_by_name:
                self.cids.append((t.arm, int(getattr(msg, "command_id")), f"{t.name} ({case.kind})"))

    def _query(self, t: Target, payload: bytes, encoding: zenoh.Encoding, code: str, req: Message | None) -> None:
        answered = False
        verdict = ""
        for reply in self.node.session.get(t.key, payload=payload, encoding=encoding, attachment=FUZZ_ATTACHMENT,
                                           timeout=self.query_timeout_s):
            answered = True
            if reply.ok is not None and t.reply_cls is not None:
                rc, resp = _classify(reply.ok.payload.to_bytes(), str(reply.ok.encoding), t.reply_cls)
                verdict = _reply_code(resp) if resp is not None else f"reply_{rc}"
            elif reply.err is not None:
                verdict = reply.err.payload.to_string().split(":", 1)[0] or "error"
            else:
                verdict = "error"
        if not answered:
            if t.consumers:  # someone should have answered
                self.unanswered.append(f"{t.name}: no reply within {self.query_timeout_s} s ({code})")
            return
        if code != "ok" and verdict != code:
            self.unanswered.append(f"{t.name}: a {code} request answered {verdict!r}, not with its code")
        if verdict != "ok" and code == "ok":
            self._bump(self.rejects, t.name, verdict)
        if code == "ok" and verdict == "ok" and req is not None and _non_finite(req) and \
                len(self.ok_on_non_finite) < 50:
            self.ok_on_non_finite.append(f"{t.name}: {req}".replace("\n", " ")[:400])

    def bridge_refusals(self, upto: int) -> None:
        """Attribute the bridge's refusals (by command id) to the command rows, for the commands sent
        before the ``upto``-th (those not attributed yet); a command the bridge took in (it decoded)
        but never answered is unanswered (a stream answers only its first target)."""
        bridged = "sim" in self.cell.players
        for arm, cid, label in self.cids[self.cids_checked:upto]:
            got = self.results[arm].get(cid)
            if not got and bridged and not label.startswith("joint_stream"):
                self.unanswered.append(f"{label}: command {cid} got no command_result")
            for r in got:
                if not r.accepted:
                    self._bump(self.rejects, label.split(" ")[0], robot_pb2.RefusalCode.Name(r.code))
        self.cids_checked = max(self.cids_checked, upto)

    def close(self) -> None:
        for r in self.results.values():
            r.close()


def run_fuzz(cell: FuzzCell | None = None, *, inputs: int = 10_000, checks: int = 5, batch: int = 0, seed: int = 0,
             rows: Sequence[str] | None = None, query_timeout_s: float = 15.0, settle_s: float = 2.5,
             services: Sequence[str] | None = None, take_lease: bool = True) -> FuzzReport:
    """Fuzz a running cell (or a new :class:`FuzzCell` of ``services``, stopped afterwards).

    Sends at least ``inputs`` samples and queries (a ``sequence`` example sends several) in rounds:
    each round gives every target of ``rows`` (default: every row of :func:`targets` for each arm
    of the cell) the same number of hypothesis examples, ``batch`` (default: sized so that the
    campaign takes about ``checks`` rounds, at least :data:`MIN_BATCH`), and ends with a check (every process alive with its token, no caught
    exception, every reject counted, every query and command answered, nothing outside the
    limits; :attr:`FuzzReport.checkpoints`). A process gone ends the campaign at that check. The
    last check waits ``settle_s`` first. Deterministic for a seed. take_lease: take each arm's
    lease over from its holder (the strategy) first, so that most commands carry it and their
    values reach the bridge's limit checks (released at the end).
    """
    own = cell is None
    c = cell if cell is not None else FuzzCell(services)
    try:
        return _Campaign(c, rows, query_timeout_s, take_lease).run(inputs, checks, batch, seed, settle_s)
    finally:
        if own:
            c.close()


def fuzz_counts(inputs: int = 10_000, seed: int = 0) -> dict[str, Any]:
    """A fresh cell fuzzed (:func:`run_fuzz`) with ``inputs`` inputs, as plain data: ``inputs``,
    ``crashes`` and the rest of the :class:`FuzzReport` (``pickbus bench faults`` takes its
    ``fuzz_inputs`` / ``fuzz_crashes``)."""
    return run_fuzz(inputs=inputs, seed=seed).summary()


def _driving(driver: "_Driver", t: Target, cases: st.SearchStrategy[Case], n: int, seed: int) -> Callable[[], None]:
    """A hypothesis-driven function sending ``n`` examples of ``cases`` to ``t``, from ``seed``."""

    @hyp_seed(seed)
    @settings(max_examples=n, database=None, deadline=None, derandomize=False, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck), report_multiple_bugs=False)
    @given(cases)
    def drive(case: Case) -> None:
        driver.send(t, case)

    return drive


def _kind_in(kinds: tuple[str, ...]) -> Callable[[Case], bool]:
    def ok(case: Case) -> bool:
        return case.kind in kinds
    return ok


#: Inputs per example, about (a ``sequence`` example sends 3 to 9): sizes the rounds.
_INPUTS_PER_EXAMPLE = 1.9
#: The fewest examples a target gets in one hypothesis run by default (each run's first example is
#: the simplest one, so small runs would send mostly that).
MIN_BATCH = 20


class _Campaign:
    """One :func:`run_fuzz`: the monitors, the driver, the rounds and their checks."""

    def __init__(self, cell: FuzzCell, rows: Sequence[str] | None, query_timeout_s: float, take_lease: bool) -> None:
        node = cell.node
        if node is None:
            raise BusError("the fuzz cell is closed")
        self.cell = cell
        self.t0 = time.monotonic()
        self.tgts = [t for t in targets(cell.cell, cell.arms, cell.players) if rows is None or t.row in rows]
        self.watched = list(cell.players) + [f"robot/{a}" for a in cell.arms if "sim" in cell.players]
        self.statuses = Statuses(node)
        self.safety = [SafetyMonitor(node, a, cell.model) for a in cell.arms]
        self.gone: list[str] = []
        self.alive_watch = node.watch_alive("*", self._on_alive)
        self.driver = _Driver(cell, node, self.tgts, query_timeout_s)
        self.take_lease = take_lease
        self.before: dict[str, dict[str, int]] = {}
        self.counted: dict[str, dict[str, int]] = {}
        self.crash_counts: dict[tuple[str, str], int] = {}
        self.crashed: list[str] = []
        self.uncounted: list[str] = []
        self.checkpoints: list[dict[str, Any]] = []

    def _on_alive(self, name: str, up: bool) -> None:
        if not up and name in self.cell.players:
            self.gone.append(f"{name} lost its liveliness token")

    def run(self, inputs: int, checks: int, batch: int, seed: int, settle_s: float) -> FuzzReport:
        d = self.driver
        try:
            self.before = self.statuses.counters_after(self.watched, time.monotonic() - 10.0, 15.0)
            if self.take_lease:
                d.take_leases()
            others = pickbus_types()
            cases = []
            for t in self.tgts:
                cs = case_strategy(t.cls, others, model=self.cell.model, command_ids=d.next_id, lease=d.lease_of(t.arm))
                allowed = ROW_KINDS.get(t.row)
                cases.append(cs if allowed is None else cs.filter(_kind_in(allowed)))
            # every target gets its share in every round: none is left out by chance
            per_round = batch if batch > 0 else max(MIN_BATCH, math.ceil(
                inputs / (_INPUTS_PER_EXAMPLE * max(1, len(self.tgts)) * max(1, checks))))
            rnd = 0
            cids_at_last_check = 0
            while True:
                for i, t in enumerate(self.tgts):
                    _driving(d, t, cases[i], per_round, seed * 100_000 + rnd * 1000 + i)()
                rnd += 1
                done = d.inputs >= inputs
                # commands of the rounds before this one have had a round to be answered; at the end, all
                upto = len(d.cids) if done else cids_at_last_check
                cids_at_last_check = len(d.cids)
                dead = self.check(settle_s if done else 1.0, upto, final=done)
                if done or dead:
                    break
            return self.report()
        finally:
            d.release_leases()
            d.close()
            for m in self.safety:
                m.close()
            self.statuses.close()
            undeclare: Callable[[], Any] | None = getattr(self.alive_watch, "undeclare", None)
            if undeclare is not None:
                undeclare()

    def check(self, settle_s: float, cids_upto: int, final: bool) -> bool:
        """Check the cell after the inputs so far; record a checkpoint. True if a process is gone."""
        d = self.driver
        t_end = time.monotonic()
        time.sleep(settle_s)
        d.bridge_refusals(cids_upto)
        dead = list(self.gone) + [f"{n} exited (code {code})" for n, code in self.cell.exit_codes().items()
                                  if code is not None]
        reported = self._count(t_end + min(settle_s, 1.2), 15.0 if final else 6.0, dead)
        crashed = dead + [f"{name}: {k} +{n} (a caught exception; see its log)"
                          for (name, k), n in self.crash_counts.items()]
        crashed += [f"{name} published no status after the fuzzing" for name in self.watched
                    if name not in reported and not any(x.startswith(name) for x in crashed)]
        self.crashed = crashed
        violations = sum(len(m.violations) for m in self.safety)
        self.checkpoints.append({"inputs": d.inputs, "wall_s": round(time.monotonic() - self.t0, 1),
                                 "crashed": len(crashed), "uncounted": len(self.uncounted),
                                 "unanswered": len(d.unanswered), "limit_violations": violations})
        return bool(dead)

    def _count(self, t_min: float, timeout_s: float, dead: list[str]) -> set[str]:
        """The counter deltas since the start from statuses received after ``t_min``, until every
        reject the fuzzer expects is counted (a busy service may count late) or ``timeout_s``; the
        services that published a status meanwhile."""
        d = self.driver
        end = time.monotonic() + timeout_s
        reported: set[str] = set()
        while True:
            after = self.statuses.counters_after(self.watched, t_min, max(0.0, end - time.monotonic()))
            reported |= set(after)
            for name, a in after.items():
                b = self.before.get(name, {})
                self.counted[name] = {k: a[k] - b.get(k, 0) for k in a if a[k] != b.get(k, 0) and
                                      (k in REJECT_CODES or k in CRASH_COUNTERS or k.startswith("refused") or
                                       "rejected" in k)}
                for k in CRASH_COUNTERS:
                    n = self.counted[name].get(k, 0)
                    if n > 0:
                        self.crash_counts[(name, k)] = max(n, self.crash_counts.get((name, k), 0))
            self.uncounted = [f"{svc}: {code} counted {self.counted.get(svc, {}).get(code, 0)} < {n} sent"
                              for svc, codes in d.expected.items() for code, n in codes.items()
                              if svc in self.counted and self.counted[svc].get(code, 0) < n]
            if (not self.uncounted and reported >= set(self.watched)) or time.monotonic() >= end or dead:
                return reported
            t_min = time.monotonic()

    def report(self) -> FuzzReport:
        d = self.driver
        return FuzzReport(
            inputs=d.inputs, examples=d.examples, crashes=len(self.crashed), crashed=self.crashed,
            per_target=d.per_target, per_kind=d.per_kind, rejects=d.rejects, counted=self.counted,
            expected=d.expected, uncounted=self.uncounted, unanswered=d.unanswered,
            ok_on_non_finite=d.ok_on_non_finite, limit_violations=[v for m in self.safety for v in m.violations],
            joint_states=sum(m.samples for m in self.safety), bridge_peak_rss_mb=round(self.cell.peak_rss_mb("sim"), 1),
            wall_s=round(time.monotonic() - self.t0, 1), checkpoints=self.checkpoints, targets=len(self.tgts))
