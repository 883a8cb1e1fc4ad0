"""``pickbus graph``: the service graph of each deployment of ``compose.yaml``, from the declared wiring.

  pickbus graph                         # every deployment the compose file lists: who feeds whom
  pickbus graph --check                 # exit 1 naming each service, input row and profile unfed
  pickbus graph --profile match,red --mermaid

Inputs: the compose file (``--file``, default ``$PICKBUS_COMPOSE``, ``./compose.yaml`` or the installed
package's copy; its ``${VAR}`` filled from the ``.env`` beside it and this environment, as
``pickbus up`` does) and the declarations (:data:`pickbus.launch.wiring.REGISTRY`). Outputs: per deployment,
the started services and for each pair the rows one outputs and the other reads, as text or as a Mermaid
flowchart (services are nodes, rows label the edges: solid for published rows, dotted for queries, in
parentheses the optional inputs); with ``--check`` each required input no started service outputs, one
line on stderr, and exit 1. The architecture page's graph (docs/design/architecture.md) is
:func:`mermaid` of the ``match`` deployment, written by ``pickbus docs``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from pickbus.launch.graph import default_compose_path, read_env_file
from pickbus.launch.wiring import Deployment, Link, Wired, deployments, wire

HELP = ("Print the service graph of each compose deployment from the declared wiring; --check fails on a "
        "started service's input that no started service outputs.")

#: the node of an input nobody outputs, in a Mermaid graph
NOBODY = "nobody"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--check", action="store_true",
                        help="exit 1 if a started service needs a row no started service outputs (named on stderr)")
    parser.add_argument("--profile", action="append", default=None, metavar="P[,P...]",
                        help="one deployment: profiles started together, comma-separated (repeat for several; "
                             "default: every deployment of the file's x-pickbus-deployments)")
    parser.add_argument("--mermaid", action="store_true", help="print Mermaid flowcharts instead of text")
    parser.add_argument("--file", default=None,
                        help="compose file (default $PICKBUS_COMPOSE, ./compose.yaml or the installed package's)")


def run(args: argparse.Namespace) -> int:
    path = Path(args.file) if args.file else default_compose_path()
    env_file = path.parent / ".env"
    env = {**(read_env_file(env_file) if env_file.is_file() else {}), **os.environ}
    listed = deployments(path)
    chosen = [_named(p, listed) for p in args.profile] if args.profile else listed
    missing = 0
    for n, dep in enumerate(chosen):
        w = wire(path, dep, env)
        print(("" if n == 0 else "\n") + (mermaid(w, title=True) if args.mermaid else text(w)), end="")
        missing += len(w.missing)
        if args.check:
            for m in w.missing:
                print(f"pickbus graph: {m}", file=sys.stderr)
    return 1 if args.check and missing else 0


def _named(value: str, listed: list[Deployment]) -> Deployment:
    """``--profile a,b``: the listed deployment of those profiles (with its variables), else a bare one."""
    profiles = tuple(p.strip() for p in value.split(",") if p.strip())
    return next((d for d in listed if not d.only and set(d.profiles) == set(profiles)), Deployment(profiles))


def _groups(links: tuple[Link, ...]) -> dict[tuple[str, str, bool, bool], list[str]]:
    """(producer, consumer, is a query, is optional) -> the row names, in declaration order, each once
    (the required edges first)."""
    out: dict[tuple[str, str, bool, bool], list[str]] = {}
    for lk in sorted(links, key=lambda lk: lk.optional):
        names = out.setdefault((lk.producer, lk.consumer, lk.row.kind == "query", lk.optional), [])
        if lk.row.name not in names:
            names.append(lk.row.name)
    return out


def _label(rows: list[str], optional: bool) -> str:
    """The rows of an edge: ``(a, b)`` when the consumer reads them only when present."""
    text = ", ".join(rows)
    return f"({text})" if optional else text


def text(w: Wired) -> str:
    """The graph of one deployment as lines: who outputs which rows to whom, then what is missing."""
    names = ", ".join(f"{i.service}[{','.join(i.arms)}]" if i.arms else i.service for i in w.instances)
    lines = [f"profile {w.deployment.name}: {names}"]
    for (producer, consumer, query, optional), rows in _groups(w.links).items():
        lines.append(f"  {producer} -> {consumer}: {'query ' if query else ''}{_label(rows, optional)}")
    lines += [f"  MISSING: {m.service} needs {m.row.name}{f' ({m.arm})' if m.arm else ''}" for m in w.missing]
    return "\n".join(lines) + "\n"


def _node(name: str) -> str:
    return name.replace("-", "_")


def mermaid(w: Wired, title: bool = False) -> str:
    """One deployment as a Mermaid flowchart: a node per started service, an edge per (producer,
    consumer) labelled with the rows (dotted: queries; in parentheses: optional inputs), a ``nobody``
    node for each missing input."""
    lines = [f"%% profile {w.deployment.name}"] if title else []
    lines.append("flowchart LR")
    for i in w.instances:
        label = i.service if i.identity == i.service else f"{i.service}<br/>({i.identity})"
        lines.append(f'  {_node(i.service)}["{label}"]')
    for (producer, consumer, query, optional), rows in _groups(w.links).items():
        arrow = ("-. ", " .->") if query else ("-- ", " -->")
        lines.append(f'  {_node(producer)} {arrow[0]}"{_label(rows, optional)}"{arrow[1]} {_node(consumer)}')
    if w.missing:
        lines.append(f'  {NOBODY}(["no producer"])')
        lines.append(f"  style {NOBODY} stroke:#c00,stroke-width:2px")
        lines += [f'  {NOBODY} -- "{m.row.name}" --> {_node(m.service)}' for m in w.missing]
    return "\n".join(lines) + "\n"
