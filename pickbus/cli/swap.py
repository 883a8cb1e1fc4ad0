"""``pickbus swap SERVICE [--set KEY=VALUE ...]``: replace one service of a running ``pickbus up`` or
``pickbus match`` with new settings, through the launcher's control socket (:mod:`pickbus.launch.control`).

The replacement starts with the old one's environment updated by each ``--set`` (``policy=predictive``
is ``PICKBUS_POLICY=predictive``; a key in capitals is taken as is), the launcher waits until it is
healthy (its own RUNNING status), then stops the old one. A strategy is stopped first (two never
command the arm). ``--cell`` picks the launcher when several run; ``--launcher PID`` names one.
Exit 0 and one JSON line on success; exit 1 with one line saying why otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from pickbus.errors import ConfigError
from pickbus.launch.control import env_key, launchers, request

__all__ = ["HELP", "add_arguments", "run"]

HELP = "Replace a service of a running pickbus up / match with new settings (healthy first, then the old one stops)."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("service", help="service name in the stack, e.g. strategy-blue, perception-blue, kinematics")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        help="a setting of the replacement (env PICKBUS_<KEY>), e.g. --set policy=predictive")
    parser.add_argument("--cell", default=None, help="the cell of the launcher to talk to (when several run)")
    parser.add_argument("--launcher", type=int, default=None, metavar="PID", help="the launcher's process id")
    parser.add_argument("--timeout", type=float, default=120.0, help="wall s for the replacement to be healthy")
    parser.add_argument("--json", action="store_true", help="(the JSON line is always printed)")


def _settings(items: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    for it in items:
        k, sep, v = it.partition("=")
        if not sep:
            raise ConfigError(f"--set {it!r}: use KEY=VALUE")
        env_key(k)  # refuses a bad key here, with one line
        out[k.strip()] = v
    return out


def _pick(cell: str | None, pid: int | None) -> dict[str, Any]:
    found = [i for i in launchers(cell) if pid is None or int(i.get("pid", 0)) == pid]
    if not found:
        raise ConfigError("no running launcher" + (f" of cell {cell}" if cell else "") +
                          (f" with pid {pid}" if pid else "") + " (pickbus up / pickbus match)")
    if len(found) > 1:
        raise ConfigError("several launchers run: " + ", ".join(f"pid {i['pid']} cell {i['cell']}" for i in found)
                          + "; choose one with --cell or --launcher")
    return found[0]


def run(args: argparse.Namespace) -> int:
    try:
        settings = _settings(args.settings)
        info = _pick(args.cell, args.launcher)
        ans = request(str(info["socket"]), {"op": "swap", "service": args.service, "set": settings,
                                            "timeout_s": args.timeout}, timeout_s=args.timeout + 60.0)
    except ConfigError as exc:
        print(f"pickbus swap: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(ans))
    if not ans.get("ok"):
        print(f"pickbus swap: {ans.get('message', 'failed')}", file=sys.stderr)
        return 1
    return 0
