"""``pickbus certs``: make the secrets of the ``secure`` profile (see :mod:`pickbus.security`).

  pickbus certs --out /run/pickbus-secrets                    # every identity of the compose graph
  pickbus certs --out DIR --services sim,strategy-blue        # add or renew some (the CA is kept)

Writes the CA, per service a certificate (common name = the service name), its key and a random
password, the router's user dictionary and the ACL generated from the key table for ``--cell``
(``DIR/router/acl.json``). Prints a JSON summary (no secret in it). Keep DIR out of the repository.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from pickbus.bus.config import DEFAULT_CELL
from pickbus.bus.wiring import Wiring
from pickbus.errors import ConfigError
from pickbus.security import SUBJECTS, make_secrets
from pickbus.security.identities import SERVICES

HELP = "Make the secure profile's CA, per-service certificates and passwords, and the router's ACL."

#: a one-shot that writes files: no key read or written (``pickbus graph``)
WIRING = Wiring()


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=os.environ.get("PICKBUS_SECRETS") or "secrets",
                        help="the secrets folder (env PICKBUS_SECRETS, default ./secrets; never commit it)")
    parser.add_argument("--services", default=",".join(SERVICES),
                        help="comma-separated identities to issue (default: every identity of the graph)")
    parser.add_argument("--cell", default=os.environ.get("PICKBUS_CELL", DEFAULT_CELL),
                        help="the cell the ACL is written for (env PICKBUS_CELL)")
    parser.add_argument("--days", type=int, default=365, help="certificate validity, days")
    parser.add_argument("--acl-subject", default="both", choices=sorted(SUBJECTS),
                        help="what an ACL subject matches: the user name, the certificate's common name, or both")


def run(args: argparse.Namespace) -> int:
    try:
        summary = make_secrets(Path(args.out), args.cell, args.services.split(","), subject=args.acl_subject,
                               days=args.days)
    except ConfigError as exc:
        raise SystemExit(str(exc)) from None
    print(json.dumps(summary))
    return 0
