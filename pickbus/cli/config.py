"""``pickbus config VERB [ARGS...]``: a verb's effective settings, and where each came from.

A service's settings are a typed dataclass (:mod:`pickbus.settings`; its verb module's
``SETTINGS``): each field a flag, most with a ``PICKBUS_*`` variable (``pickbus VERB --help`` names
it). This verb reads them exactly as the service would at its start, with ARGS and the environment
it is run in, and reports for each setting its value and its source: ``flag`` (given in ARGS),
``env NAME`` (from that variable) or ``default``; an invalid value is the service's own error. For
the other verbs (match, demo, bench, ...), whose flag defaults may come from variables, the sources
are found by parsing again: without ARGS, then without each ``PICKBUS_*`` variable in turn. The bus settings every
service resolves at its start (cell, router, identity) follow, and an unknown ``PICKBUS_*`` name (a
typo, which every service refuses at its start) is reported. ``--variables`` lists every variable
pickbus reads (:data:`pickbus.environment.VARIABLES`).
"""

from __future__ import annotations

import argparse
import json
import os
from typing import Any

from pickbus import environment
from pickbus.bus.config import BusConfig
from pickbus.errors import ConfigError
from pickbus.settings import Settings

HELP = "Show a verb's effective settings and where each came from (flag, environment, default)."

#: settings that are not a service's (help, the JSON switch)
_SKIP = {"help"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("verb", nargs="?", help="the verb whose settings to show (e.g. strategy, sim, perception)")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="the verb's own flags, as it would be started")
    parser.add_argument("--variables", action="store_true", help="list every PICKBUS_* variable pickbus reads")
    parser.add_argument("--json", action="store_true", help="one JSON object")


def _parse(verb: str, argv: list[str], env: dict[str, str]) -> tuple[dict[str, Any], dict[str, str]]:
    """(dest -> value, dest -> flag) of ``verb``'s parser built and run under ``env``."""
    from pickbus.cli.main import verb_parser

    with environment.replaced(env):
        _mod, parser = verb_parser(verb)
        ns = parser.parse_args(argv)
    flags = {a.dest: (a.option_strings[-1] if a.option_strings else a.dest) for a in parser._actions}
    return {k: v for k, v in vars(ns).items() if k not in _SKIP}, flags


def settings(verb: str, argv: list[str], env: dict[str, str]) -> list[dict[str, Any]]:
    """Each setting of ``verb``: ``name`` (its flag), ``value`` and ``source`` (see the module doc).
    A service's (its module's ``SETTINGS``, a :class:`pickbus.settings.Settings`) are read exactly as
    the service reads them, ConfigError on an invalid one."""
    from pickbus.cli.main import verb_parser

    mod, parser = verb_parser(verb)
    typed: type[Settings] | None = getattr(mod, "SETTINGS", None)
    if typed is not None:
        return typed.from_args(parser.parse_args(argv), env).rows()
    given, flags = _parse(verb, argv, env)
    plain, _ = _parse(verb, [], env) if argv else (given, flags)
    ours = sorted(n for n in env if n.startswith(environment.PREFIX))
    without = {n: _parse(verb, [], {k: v for k, v in env.items() if k != n})[0] for n in ours}
    out = []
    for dest, value in given.items():
        if argv and value != plain.get(dest):
            source = "flag"
        else:
            src = next((n for n in ours if without[n].get(dest) != value), None)
            source = f"env {src}" if src else "default"
        out.append({"name": flags.get(dest, dest), "value": value, "source": source})
    return out


def _bus(env: dict[str, str]) -> dict[str, Any]:
    with environment.replaced(env):
        cfg = BusConfig.from_env()
    return {"cell": cfg.cell, "router": list(cfg.connect), "mode": cfg.mode,
            "identity": env.get("PICKBUS_IDENTITY", ""), "secure": bool(env.get("PICKBUS_SECRETS"))}


def run(args: argparse.Namespace) -> int:
    env = dict(os.environ)
    if args.variables:
        if args.json:
            print(json.dumps(dict(environment.VARIABLES)))
        else:
            for name, what in environment.VARIABLES.items():
                print(f"{name:<32} {what}")
        return 0
    if not args.verb:
        raise ConfigError("name a verb (e.g. `pickbus config strategy --team red`) or pass --variables")
    from pickbus.cli.main import VERBS

    if args.verb not in VERBS:
        raise ConfigError(f"unknown verb {args.verb!r}; valid verbs: {', '.join(VERBS)}")
    argv = [a for a in args.args if a != "--"]
    rows = settings(args.verb, argv, env)
    bad = environment.unknown(env)
    doc = {"verb": args.verb, "settings": rows, "bus": _bus(env), "unknown_variables": bad}
    if args.json:
        print(json.dumps(doc, default=str))
        return 0
    width = max((len(r["name"]) for r in rows), default=10)
    for r in rows:
        print(f"{r['name']:<{width}}  {json.dumps(r['value'], default=str):<30}  {r['source']}")
    b = doc["bus"]
    print(f"bus: cell {b['cell']}, router {','.join(b['router'])}, mode {b['mode']}"
          + (f", identity {b['identity']}" if b["identity"] else "") + (", secure" if b["secure"] else ""))
    if bad:
        print(f"unknown PICKBUS_* variables (every service refuses them at its start): {', '.join(bad)}")
    return 0
