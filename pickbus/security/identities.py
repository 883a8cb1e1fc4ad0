"""Service identities: who a bus session is, for authentication and the ACL.

A session's identity is ``PICKBUS_IDENTITY`` when set, else its node name mapped by
:data:`ALIASES` (the shell tools, ``pickbus match-start`` included, are the ``operator``; a
probe's process id suffix is dropped: ``health-4242`` is ``health``). The identity is the Zenoh
user name, the certificate's common name and the ACL subject, and names the folder of its secrets
(``pickbus certs``).
"""

from __future__ import annotations

import os
import re

__all__ = ["identity_for", "ALIASES", "SERVICES", "TOURNAMENT_IDENTITY"]

#: Node names of the shell tools and helpers, by the identity they run as.
ALIASES: dict[str, str] = {
    "cli-send": "operator", "cli-services": "operator", "echo": "operator", "status": "operator",
    "match-start": "operator", "health": "health",
}

#: Every identity ``pickbus certs`` makes by default (the compose graph, the shell tools, the tests).
SERVICES: tuple[str, ...] = (
    "router", "sim", "gateway", "kinematics", "gripper", "perception-blue", "perception-red", "camera-blue",
    "camera-red", "strategy-blue", "strategy-red", "referee", "recorder", "view", "match", "demo", "health",
    "operator", "player", "tests",
)

#: ``pickbus tournament``'s own session in a secure match (it watches; it commands nothing).
TOURNAMENT_IDENTITY = "tournament"

_PID = re.compile(r"^(.*?)-\d+$")


def identity_for(node_name: str) -> str:
    """The identity a node called ``node_name`` authenticates as (see the module docstring)."""
    env = os.environ.get("PICKBUS_IDENTITY", "")
    if env:
        return env
    if node_name in ALIASES:
        return ALIASES[node_name]
    m = _PID.match(node_name)
    if m and m.group(1) in ALIASES:
        return ALIASES[m.group(1)]
    return node_name
