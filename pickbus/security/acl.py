"""The router's access control list, generated from the key table (:mod:`pickbus.bus.keys`).

:data:`ACCESS` says, per service identity, which rows of the key table it publishes, subscribes to,
queries and answers, as the services use them (arm-bound identities such as ``strategy-blue`` only
for their arm). :func:`acl` turns it into Zenoh's ``access_control`` block with
``default_permission: deny``: anything not listed is refused by the router, both ways.

How a Zenoh message is allowed, per use of a key (ingress: from that session into the router,
egress: from the router to it):

- publish: ingress ``put``
- subscribe: ingress ``declare_subscriber``, egress ``put``
- query: ingress ``query``, egress ``reply``
- answer (queryable): ingress ``declare_queryable`` and ``reply``, egress ``query``
- every identity: its own liveliness token and status, the clock, watching ``alive/**`` (tokens and
  liveliness queries), and the egress of ``declare_subscriber`` / ``declare_queryable`` on the whole
  cell. That last one only tells a session that someone listens (Zenoh's matching status): a publisher
  whose router does not report a matching subscriber does not send, and the sim's cameras do not
  render unwatched (measured pitfall).

A subscriber's key expression must fit inside a rule's, so the recorder's ``pickbus/<cell>/**`` has
its own broad read rule (``read_all``). With several matching subjects one Allow wins, so each
identity is one subject (its user name and, with mutual TLS, its certificate's common name).
Only ``referee``, ``recorder``, ``demo`` and ``tests`` read ``sim/truth``. An identity may declare
only its own liveliness token (and its aliases'), so a lease holder's name is authenticated; the
``tests`` identity may take any name (test clients are lease holders under many names).
"""

from __future__ import annotations

import dataclasses
from typing import Any

from pickbus.bus import keys
from pickbus.bus.keys import KeySpec
from pickbus.security.identities import ALIASES

__all__ = ["Access", "ACCESS", "acl", "rules_for", "TRUTH_READERS"]

K = keys
_COMMANDS = (K.JOINT_TARGET, K.JOINT_TRAJECTORY, K.JOINT_STREAM, K.STOP, K.GRIPPER_COMMAND, K.RECOVER, K.LEASE_HEARTBEAT)
_ROBOT_OUT = (K.JOINT_STATE, K.GRIPPER_STATE, K.CAMERA_IMAGE, K.MOTION_STATE, K.COMMAND_RESULT, K.ROBOT_STATUS,
              K.LEASE_STATE)
_QUERIES = (K.FK, K.JACOBIAN, K.IK, K.PLAN, K.GRIPPER_ACTION, K.PREDICT, K.LEASE)
_KIN = (K.FK, K.JACOBIAN, K.IK, K.PLAN)
#: Every row someone publishes (a test rig, or a replay of any recorded key).
_ANY_PUB = tuple(k for k in keys.KEYS if k.kind in ("pub", "sub"))
#: Keys the match launcher latches (pickbus/launch/latch.py: it answers gets on them for a successor).
_LATCHED = (K.STRATEGY_STATE, K.MATCH_START)
#: Everything a strategy (or an operator) watches of its arm and the match (the middle camera is a
#: sensor, like the arm cameras: a course script's ObjectDetector reads it; a course script's own
#: ROS topics: rospy.Subscriber on a name the script publishes).
_WATCH = (*_ROBOT_OUT, K.DETECTIONS, K.TURNTABLE, K.DEBUG_IMAGE, K.GRIPPER_EVENTS, K.MATCH_START, K.STRATEGY_STATE,
          K.SCORE, K.MATCH_EVENTS, K.MID_IMAGE, K.MID_DEPTH, K.STRATEGY_ROS)


@dataclasses.dataclass(frozen=True)
class Access:
    """What one identity may do. ``arm``: the arm its arm-bound keys are limited to (``*``: every arm).
    ``read_all``: subscribe to the whole cell (``pickbus/<cell>/**``, truth included)."""

    pub: tuple[KeySpec, ...] = ()
    sub: tuple[KeySpec, ...] = ()
    query: tuple[KeySpec, ...] = ()
    serve: tuple[KeySpec, ...] = ()
    arm: str = "*"
    read_all: bool = False
    any_status: bool = False   # read every service's status (health probes, status, view)
    #: a lockstep participant: publishes its own ``lockstep/done/<name>``, reads the releases and the
    #: others' done markers (a release names the markers to wait for)
    lockstep: bool = False


_SIM = Access(pub=(*_ROBOT_OUT, K.CLOCK, K.SIM_TRUTH, K.OVERVIEW_IMAGE, K.MID_IMAGE, K.MID_DEPTH, K.LOCKSTEP_RELEASE,
                   K.LOCKSTEP_STATE),
              sub=(*_COMMANDS, K.DETECTIONS, K.MATCH_START, K.CAMERA_DEMAND, K.LOCKSTEP_DONE), serve=(K.LEASE,))
_GATEWAY = Access(pub=_ROBOT_OUT, sub=(*_COMMANDS, K.MATCH_START), serve=(K.LEASE,))


def _perception(arm: str) -> Access:
    return Access(pub=(K.DETECTIONS, K.TURNTABLE, K.DEBUG_IMAGE, K.CAMERA_DEMAND),
                  sub=(K.CAMERA_IMAGE, K.JOINT_STATE, K.MATCH_START, K.DETECTION_DEMAND),
                  serve=(K.PREDICT,), arm=arm, lockstep=True)


def _strategy(arm: str) -> Access:
    return Access(pub=(K.JOINT_TARGET, K.JOINT_TRAJECTORY, K.JOINT_STREAM, K.STOP, K.RECOVER, K.LEASE_HEARTBEAT, K.STRATEGY_STATE,
                       K.STRATEGY_TF, K.STRATEGY_ROS, K.DETECTION_DEMAND),
                  sub=_WATCH, query=(*_QUERIES, *_LATCHED), arm=arm, lockstep=True)


ACCESS: dict[str, Access] = {
    "router": Access(),
    "sim": _SIM,
    "gateway": _GATEWAY,
    "kinematics": Access(serve=_KIN),
    "gripper": Access(pub=(K.GRIPPER_COMMAND, K.GRIPPER_EVENTS), sub=(K.COMMAND_RESULT, K.GRIPPER_STATE),
                      serve=(K.GRIPPER_ACTION,), lockstep=True),
    **{f"perception-{a}": _perception(a) for a in keys.ARMS},
    **{f"camera-{a}": Access(pub=(K.CAMERA_IMAGE,), arm=a) for a in keys.ARMS},
    **{f"strategy-{a}": _strategy(a) for a in keys.ARMS},
    "referee": Access(pub=(K.SCORE, K.MATCH_EVENTS, K.MATCH_START), sub=(K.SIM_TRUTH, K.MATCH_START), lockstep=True),
    "recorder": Access(pub=(K.RECORDING_GAP,), read_all=True, any_status=True),
    "view": Access(sub=(K.JOINT_STATE, K.CAMERA_IMAGE, K.COMMAND_RESULT, K.ROBOT_STATUS, K.DETECTIONS, K.DEBUG_IMAGE,
                        K.STRATEGY_TF, K.SCORE, K.MATCH_EVENTS), any_status=True),
    "match": Access(sub=(K.SCORE, K.MATCH_EVENTS, K.OVERVIEW_IMAGE, K.LEASE_STATE, *_LATCHED), serve=_LATCHED,
                    any_status=True),
    # pickbus tournament: watches a secure match as the match launcher does, plus who holds the
    # lockstep clock (a hang, a slow side) and the overview camera (the report's strip)
    "tournament": Access(sub=(K.SCORE, K.MATCH_EVENTS, K.OVERVIEW_IMAGE, K.LEASE_STATE, K.LOCKSTEP_STATE, *_LATCHED),
                         any_status=True),
    "demo": Access(pub=_COMMANDS, query=_QUERIES, read_all=True, any_status=True),
    "health": Access(sub=(K.ROBOT_STATUS,), any_status=True),
    # the shell tools; pickbus match-start publishes the match start of a wall-clock cell (and reads
    # it first: a second start is refused)
    "operator": Access(pub=(*_COMMANDS, K.MATCH_START), sub=(*_WATCH, K.CLOCK, K.LOCKSTEP_STATE), query=_QUERIES,
                       any_status=True),
    # pickbus play: a replay publishes whichever recorded keys it is given (a replaced service's
    # inputs, an arm's commands), asks for the lease of the arms it commands (it plays them under its
    # own lease, services/recorder/play_lease.py) and watches their lease and answers (and, under
    # --after-arrivals, their motion states: services/recorder/play_arrivals.py); no truth
    "player": Access(pub=_ANY_PUB, sub=(K.LEASE_STATE, K.COMMAND_RESULT, K.MOTION_STATE),
                     query=(K.LEASE,)),
    "tests": Access(pub=_ANY_PUB, query=_QUERIES,
                    serve=tuple(k for k in keys.KEYS if k.kind != "token"), read_all=True, any_status=True),
}

#: The identities allowed to read ``sim/truth`` (a test checks the generated ACL against it).
TRUTH_READERS = frozenset({"referee", "recorder", "demo", "tests"})


def _exprs(rows: tuple[KeySpec, ...], cell: str, arm: str) -> list[str]:
    out: list[str] = []
    for r in rows:
        if r.kind == "token":
            continue
        e = r.expr(cell, arm=arm if "{arm}" in r.template else None,
                   service="*" if "{service}" in r.template else None,
                   topic="**" if "{topic}" in r.template else None)
        if e not in out:
            out.append(e)
    return out


def _tokens(identity: str, cell: str) -> list[str]:
    if identity == "tests":   # test clients take any name (the lease holder's)
        return [keys.ALIVE.expr(cell, service="**")]
    names = [identity, *(n for n, i in ALIASES.items() if i == identity)]
    return [keys.ALIVE.expr(cell, service=n) for n in names]


def rules_for(identity: str, access: Access, cell: str) -> list[dict[str, Any]]:
    """The Zenoh ACL rules of one identity (ids prefixed with the identity)."""
    a = access.arm
    cellx = keys.cell_keys(cell)
    alive = keys.ALIVE.expr(cell, service="**")
    own = [keys.SERVICE_STATUS.expr(cell, service=n) for n in (identity, *(n for n, i in ALIASES.items()
                                                                           if i == identity))]
    status = [keys.SERVICE_STATUS.expr(cell, service="*")] if access.any_status else []
    reads = [cellx] if access.read_all else [*_exprs(access.sub, cell, a), keys.CLOCK.expr(cell), *status]
    pubs = [*_exprs(access.pub, cell, a), *own]
    if access.lockstep:
        pubs += [keys.LOCKSTEP_DONE.expr(cell, service=n) for n in (identity, *(n for n, i in ALIASES.items()
                                                                                if i == identity))]
        if not access.read_all:
            reads += _exprs((K.LOCKSTEP_RELEASE, K.LOCKSTEP_DONE), cell, a)
    rules: list[tuple[str, str, list[str], list[str]]] = [
        ("token", "ingress", ["liveliness_token"], _tokens(identity, cell)),
        ("watch", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], [alive]),
        ("watch-out", "egress", ["liveliness_token", "reply"], [alive]),
        ("matching", "egress", ["declare_subscriber", "declare_queryable"], [cellx]),
        ("pub", "ingress", ["put", "delete"], pubs),
        ("sub", "ingress", ["declare_subscriber"], reads),
        ("sub-out", "egress", ["put", "delete"], reads),
    ]
    if access.query:
        q = _exprs(access.query, cell, a)
        rules += [("query", "ingress", ["query"], q), ("query-out", "egress", ["reply"], q)]
    if access.serve:
        s = _exprs(access.serve, cell, a)
        rules += [("serve", "ingress", ["declare_queryable", "reply"], s), ("serve-out", "egress", ["query"], s)]
    return [{"id": f"{identity}:{rid}", "permission": "allow", "flows": [flow], "messages": msgs, "key_exprs": ex}
            for rid, flow, msgs, ex in rules if ex]


def acl(cell: str, identities: list[str] | None = None, *, usernames: bool = True,
        cert_common_names: bool = False) -> dict[str, Any]:
    """Zenoh's ``access_control`` block for ``cell``: default deny, one subject and policy per identity
    (``identities``: default every identity of :data:`ACCESS`). A subject matches the user name and/or
    (mutual TLS) the certificate's common name; both given: a session needs both."""
    if not usernames and not cert_common_names:
        raise ValueError("an ACL subject needs usernames or cert_common_names")
    names = list(ACCESS) if identities is None else identities
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    for n in names:
        access = ACCESS.get(n)
        if access is None:
            continue   # an identity with no entry gets nothing: default deny
        rs = rules_for(n, access, cell)
        rules += rs
        subj: dict[str, Any] = {"id": f"subject:{n}"}
        if usernames:
            subj["usernames"] = [n]
        if cert_common_names:
            subj["cert_common_names"] = [n]
        subjects.append(subj)
        policies.append({"id": f"policy:{n}", "rules": [r["id"] for r in rs], "subjects": [subj["id"]]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
