"""Who may use the bus: identities, certificates and passwords, and the router's ACL (the ``secure``
profile). :func:`make_secrets` writes a complete secrets folder (``pickbus certs``); a session gets
its credentials from it through :meth:`pickbus.bus.config.BusConfig.for_identity`."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable

from pickbus.security.acl import acl
from pickbus.security.identities import SERVICES

__all__ = ["make_secrets", "SUBJECTS"]

#: What an ACL subject matches: (user name, certificate common name).
SUBJECTS = {"user": (True, False), "cert": (False, True), "both": (True, True)}


def make_secrets(out: Path, cell: str, services: Iterable[str] = SERVICES, *, subject: str = "both",
                 days: int = 365) -> dict[str, Any]:
    """Write (or complete) the secrets folder ``out`` for ``services`` and the ACL of ``cell``
    (``out/router/acl.json``, every identity of the folder); returns a summary without secrets."""
    # imported here: every service imports this package (its identities), few write certificates, and
    # the x509 library costs every process 40 ms of start-up
    from pickbus.security.certs import write_secrets

    names = write_secrets(out, services, days=days)
    if not (out / "router" / "password").exists():
        write_secrets(out, ["router"], days=days)
    every = sorted(p.name for p in out.iterdir() if (p / "password").is_file())
    users, certs = SUBJECTS[subject]
    block = acl(cell, every, usernames=users, cert_common_names=certs)
    path = out / "router" / "acl.json"
    path.write_text(json.dumps(block, indent=1))
    os.chmod(path, 0o600)
    return {"out": str(out), "issued": names, "identities": every, "cell": cell, "acl_rules": len(block["rules"]),
            "acl_subject": subject}
