"""Hypothesis strategies for bad bus input: what :mod:`pickbus.testing.fuzz` sends.

A :class:`Case` is one fuzz example for one target (a key-table row and its concrete key): one or
more raw samples ``(payload, encoding)``, built by one of the :data:`KINDS`:

- ``random``: random bytes under the target's own encoding;
- ``truncated``: a valid message of the target's type cut short;
- ``wrong_type``: a valid message of another ``pickbus.v1`` type, with that type's encoding;
- ``bad_encoding``: valid bytes under a non-protobuf or malformed encoding;
- ``values``: the target's type with hostile values: NaN, +-inf, huge and subnormal numbers,
  out-of-limit joint values, unknown enum values, wrong lengths;
- ``sequence``: a burst of one plausible message with out-of-order and duplicate header
  sequence numbers and stamps (and, for commands, repeated command ids).

Messages are generated from the protobuf descriptors (any type, any nesting), so a new field or
message is fuzzed without touching this file. The limits used for joint values are the world's
Panda limits (:class:`pickbus.kin.panda.PandaModel`).
"""

from __future__ import annotations

import math
from typing import Any, Callable, NamedTuple

from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message
from hypothesis import strategies as st

from pickbus.bus import wire
from pickbus.bus.wire import PROTOBUF_MIME
from pickbus.kin.panda import PandaModel

__all__ = ["Case", "KINDS", "case_strategy", "message_strategy", "joint_values", "HOSTILE_FLOATS",
           "pickbus_types"]

KINDS = ("random", "truncated", "wrong_type", "bad_encoding", "values", "sequence")

#: Numbers that break careless code: NaN, infinities, the extremes of a double, subnormals, -0.
HOSTILE_FLOATS = (math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -5e-324, -0.0,
                  1e-300, 1e12, -1e12, 4.0, -4.0)
#: Repeated double fields that hold joint values (rad or rad/s): fuzzed around the Panda's limits.
JOINT_FIELDS = frozenset({"position", "position_cmd", "velocity", "q", "seed", "start", "effort_ext"})

_F = FieldDescriptor
_INT_RANGES: dict[int, tuple[int, int]] = {
    _F.TYPE_INT32: (-2**31, 2**31 - 1), _F.TYPE_SINT32: (-2**31, 2**31 - 1), _F.TYPE_SFIXED32: (-2**31, 2**31 - 1),
    _F.TYPE_INT64: (-2**63, 2**63 - 1), _F.TYPE_SINT64: (-2**63, 2**63 - 1), _F.TYPE_SFIXED64: (-2**63, 2**63 - 1),
    _F.TYPE_UINT32: (0, 2**32 - 1), _F.TYPE_FIXED32: (0, 2**32 - 1),
    _F.TYPE_UINT64: (0, 2**64 - 1), _F.TYPE_FIXED64: (0, 2**64 - 1),
}
_BAD_ENCODINGS = ("text/plain", "zenoh/bytes", "application/json", PROTOBUF_MIME, f"{PROTOBUF_MIME};",
                  f"{PROTOBUF_MIME};pickbus.v1.NoSuchType", "application/protobuf ; x", "application/octet-stream")


class Case(NamedTuple):
    """One example: ``kind`` (one of :data:`KINDS`) and the raw samples to send, in order."""

    kind: str
    samples: list[tuple[bytes, str]]


def pickbus_types() -> list[type[Message]]:
    """Every ``pickbus.v1`` message class (the pool the ``wrong_type`` kind draws from)."""
    wire.load_types()
    import pickbus.v1 as v1
    import importlib
    import pkgutil

    out: list[type[Message]] = []
    for mod in pkgutil.iter_modules(v1.__path__):
        if mod.name.endswith("_pb2"):
            m = importlib.import_module(f"pickbus.v1.{mod.name}")
            for name in sorted(m.DESCRIPTOR.message_types_by_name):
                out.append(getattr(m, name))
    return out


def floats() -> st.SearchStrategy[float]:
    """Plain and hostile doubles."""
    return st.one_of(st.sampled_from(HOSTILE_FLOATS), st.floats(-5.0, 5.0), st.floats(allow_nan=True, allow_infinity=True))


def joint_values(model: PandaModel | None = None) -> st.SearchStrategy[list[float]]:
    """Joint vectors: mostly 7 values, each inside the limits, just outside, far outside or hostile;
    sometimes the wrong length."""
    m = model or PandaModel()
    lo, hi = m.q_lower, m.q_upper

    def one(i: int) -> st.SearchStrategy[float]:
        return st.one_of(st.floats(lo[i], hi[i]), st.floats(hi[i] + 1e-4, hi[i] + 0.5),
                         st.floats(lo[i] - 0.5, lo[i] - 1e-4), st.sampled_from(HOSTILE_FLOATS))

    seven = st.tuples(*(one(i) for i in range(7))).map(list)
    return st.one_of(seven, seven, seven, st.lists(floats(), max_size=12))


_SCALARS: dict[str, st.SearchStrategy[Any]] = {}
_MESSAGES: dict[tuple[str, int], st.SearchStrategy[Message]] = {}
_JOINT = joint_values()


def _scalar(fd: FieldDescriptor, joint: st.SearchStrategy[list[float]]) -> st.SearchStrategy[Any]:
    """The values of one scalar field (cached by field)."""
    got = _SCALARS.get(fd.full_name)
    if got is None:
        got = _SCALARS[fd.full_name] = _scalar_new(fd)
    return got


def _scalar_new(fd: FieldDescriptor) -> st.SearchStrategy[Any]:
    t = fd.type
    if t in (_F.TYPE_DOUBLE, _F.TYPE_FLOAT):
        return floats()
    if t in _INT_RANGES:
        lo, hi = _INT_RANGES[t]
        return st.one_of(st.integers(lo, hi), st.sampled_from(sorted({lo, hi, 0, max(lo, -1), 1})))
    if t == _F.TYPE_BOOL:
        return st.booleans()
    if t == _F.TYPE_STRING:
        return st.one_of(st.text(max_size=24), st.sampled_from(["", "blue", "red", "production", "static_blue_0",
                                                                  "\x00", "../../etc", "9" * 30]))
    if t == _F.TYPE_BYTES:
        return st.binary(max_size=96)
    if t == _F.TYPE_ENUM and fd.enum_type is not None:
        known = [v.number for v in fd.enum_type.values]
        return st.one_of(st.sampled_from(known), st.integers(-2**31, 2**31 - 1))
    raise TypeError(f"no strategy for field {fd.full_name} of type {t}")


def message_strategy(cls: type[Message], depth: int = 2,
                     joint: st.SearchStrategy[list[float]] | None = None) -> st.SearchStrategy[Message]:
    """Messages of ``cls`` with some fields set to hostile values (recursing ``depth`` levels)."""
    if joint is None:
        k = (wire.type_name(cls), depth)
        if k not in _MESSAGES:
            _MESSAGES[k] = message_strategy(cls, depth, _JOINT)
        return _MESSAGES[k]
    jv = joint

    @st.composite
    def build(draw: Callable[..., Any]) -> Message:
        msg = cls()
        _fill(draw, msg, msg.DESCRIPTOR, depth, jv)
        return msg

    return build()


def _fill(draw: Callable[..., Any], msg: Message, desc: Any, depth: int,
          jv: st.SearchStrategy[list[float]]) -> None:
    for fd in desc.fields:
        if fd.name not in JOINT_FIELDS and not draw(st.booleans()):  # joint values: always (the point)
            continue
        repeated = fd.is_repeated
        if fd.type == _F.TYPE_MESSAGE:
            mt = fd.message_type
            if depth <= 0 or mt is None or mt.GetOptions().map_entry:
                continue
            sub_cls = wire.message_class(mt.full_name)
            if sub_cls is None:
                continue
            n = draw(st.integers(0, 3)) if repeated else 1
            for _ in range(n):
                child = getattr(msg, fd.name).add() if repeated else getattr(msg, fd.name)
                if not repeated:
                    child.SetInParent()
                _fill(draw, child, sub_cls.DESCRIPTOR, depth - 1, jv)
            continue
        try:
            if repeated:
                if fd.type in (_F.TYPE_DOUBLE, _F.TYPE_FLOAT) and fd.name in JOINT_FIELDS:
                    values = draw(jv)
                else:
                    values = draw(st.lists(_scalar(fd, jv), max_size=10))
                getattr(msg, fd.name).extend(values)
            else:
                setattr(msg, fd.name, draw(_scalar(fd, jv)))
        except (ValueError, TypeError, OverflowError):  # e.g. a double too large for a float field
            continue


def _encoding(cls: type[Message]) -> str:
    return wire.encoding_string(cls)


def _plausible(cls: type[Message], model: PandaModel) -> Message:
    """A well-formed message of ``cls``: seven joint names and values inside the limits where it has them."""
    msg = cls()
    names = msg.DESCRIPTOR.fields_by_name
    q = list(model.q_neutral)
    for f in ("position", "position_cmd", "q", "seed", "start"):
        if f in names and names[f].is_repeated and names[f].type == _F.TYPE_DOUBLE:
            getattr(msg, f).extend(q)
    if "name" in names and names["name"].is_repeated:
        getattr(msg, "name").extend(f"panda_joint{i}" for i in range(1, 8))
    if "points" in names and names["points"].message_type is not None:  # a trajectory: one point, 1 s out
        p = getattr(msg, "points").add()
        p.position.extend(q)
        p.time_from_start_s = 1.0
    return msg


def case_strategy(cls: type[Message], others: list[type[Message]], *, model: PandaModel | None = None,
                  command_ids: Callable[[], int] | None = None,
                  lease: Callable[[], str] | None = None) -> st.SearchStrategy[Case]:
    """Examples for a target whose input type is ``cls``; ``others``: the types ``wrong_type`` draws from.

    command_ids: gives a fresh command id for every generated message that has a ``command_id``
    (so the bridge's answers can be told apart); duplicates come from the ``sequence`` kind.
    lease: gives the arm's lease id, put into most messages with a ``lease`` field (so that their
    values reach the bridge's limit checks, not only its lease check).
    """
    m = model or PandaModel()
    enc = _encoding(cls)
    wrong = [o for o in others if o is not cls]
    has_header = "header" in cls.DESCRIPTOR.fields_by_name
    has_cid = "command_id" in cls.DESCRIPTOR.fields_by_name
    has_lease = "lease" in cls.DESCRIPTOR.fields_by_name
    msgs = message_strategy(cls, joint=joint_values(m))

    @st.composite
    def build(draw: Callable[..., Any]) -> Case:
        def stamp(msg: Message) -> Message:
            if has_cid and command_ids is not None:
                setattr(msg, "command_id", command_ids())
            if has_lease and lease is not None and draw(st.integers(0, 9)) < 8:
                setattr(msg, "lease", lease())
            return msg

        kind = draw(st.sampled_from(KINDS))
        if kind == "random":
            return Case(kind, [(draw(st.binary(min_size=1, max_size=600)), enc)])
        if kind == "truncated":
            full = stamp(draw(msgs)).SerializeToString()
            if len(full) < 2:
                full = stamp(_plausible(cls, m)).SerializeToString() + b"\x0a\x05abcde"
            cut = draw(st.integers(1, max(1, len(full) - 1)))
            return Case(kind, [(full[:cut], enc)])
        if kind == "wrong_type":
            other = draw(st.sampled_from(wrong))
            body = draw(message_strategy(other, depth=1)).SerializeToString()
            return Case(kind, [(body, _encoding(other))])
        if kind == "bad_encoding":
            body = stamp(_plausible(cls, m)).SerializeToString()
            return Case(kind, [(body, draw(st.sampled_from(_BAD_ENCODINGS)))])
        if kind == "values":
            return Case(kind, [(stamp(draw(msgs)).SerializeToString(), enc)])
        # sequence: one plausible message, re-sent with shuffled / repeated seq and stamps
        base = stamp(_plausible(cls, m))
        seqs = draw(st.lists(st.integers(0, 2**64 - 1), min_size=2, max_size=8))
        dup = draw(st.integers(0, len(seqs) - 1))
        seqs.insert(dup, seqs[dup])                                     # at least one duplicate
        stamps = draw(st.lists(st.integers(-2**63, 2**63 - 1), min_size=len(seqs), max_size=len(seqs)))
        out = []
        for s, t in zip(seqs, stamps):
            msg = type(base)()
            msg.CopyFrom(base)
            if has_header:
                h = getattr(msg, "header")
                h.seq, h.stamp_ns = s, t
            out.append((msg.SerializeToString(), enc))
        return Case(kind, out)

    return build()
