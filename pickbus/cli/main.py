"""``pickbus`` console script: an explicit registry of verbs, each a module with
``add_arguments(parser)`` and ``run(args) -> int``. Modules are imported only when their verb runs,
so ``pickbus --help`` stays fast."""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import sys
from pathlib import Path
from typing import Any, NoReturn, Protocol, Sequence, cast

from pickbus.errors import PickbusError

__all__ = ["main", "VERBS", "verb_parser"]


class VerbModule(Protocol):
    HELP: str

    def add_arguments(self, parser: argparse.ArgumentParser) -> None: ...

    def run(self, args: argparse.Namespace) -> int: ...


#: verb name -> (module, one-line help). The one place a verb is registered.
VERBS: dict[str, tuple[str, str]] = {
    "setup": ("pickbus.cli.setup", "fetch the robot model and generate AprilTag textures"),
    "router": ("pickbus.cli.router", "run the embedded Zenoh router"),
    "sim": ("bridge.sim.node", "run the MuJoCo sim bridge (the challenge world on the bus)"),
    "gateway": ("bridge.real.node", "run the libfranka gateway (a real Panda/FR3 or franky-sim on the bus)"),
    "echo": ("pickbus.cli.echo", "print decoded messages on a key"),
    "services": ("pickbus.cli.services", "list live services from their liveliness tokens"),
    "up": ("pickbus.cli.up", "run the cell of compose.yaml as local processes (restart policies, one log)"),
    "status": ("pickbus.cli.status", "every live service: host, pid, version, uptime, state, rates, restarts"),
    "health": ("pickbus.cli.health", "exit 0 if a service is alive and RUNNING, 1 otherwise (healthchecks)"),
    "send": ("pickbus.cli.send", "send a joint target or gripper command to a robot"),
    "demo": ("pickbus.cli.demo", "run the demo job and write its outputs under runs/"),
    "kinematics": ("services.kinematics.service", "run the kinematics service (FK, IK, plan)"),
    "gripper": ("services.gripper.service", "run the gripper service (Franka Hand semantics)"),
    "perception": ("services.perception.service", "run the perception service for one arm"),
    "camera": ("services.camera.service", "run a real camera (device, file or URL) as an arm's camera/image"),
    "strategy": ("services.strategy.service", "run a strategy (static | periodic | predictive) for one team"),
    "match": ("pickbus.cli.match", "play one match: every service as its own process, JSON result"),
    "course": ("pickbus.cli.course", "run a course solution (labs/final/final.py) unchanged in a match, JSON result"),
    "tournament": ("pickbus.cli.tournament", "play course scripts and built-in strategies against each other: standings, HTML report"),
    "match-start": ("pickbus.cli.match_start", "start a match on a wall-clock cell: MatchStart, latched (operator)"),
    "swap": ("pickbus.cli.swap", "replace a service of a running pickbus up / match with new settings"),
    "referee": ("services.referee.service", "run the referee (sim only): live and final score"),
    "record": ("services.recorder.service", "record the bus to an MCAP file"),
    "play": ("services.recorder.play", "replay an MCAP recording onto the bus"),
    "view": ("services.viewer.service", "serve the live bus to the Foxglove app (WebSocket, port 8765)"),
    "inspect": ("services.recorder.inspect", "summarise an MCAP recording"),
    "mcap": ("services.recorder.mcap_cli", "MCAP file tools (recover)"),
    "keys": ("pickbus.cli.keys", "print the key table (the bus contract)"),
    "docs": ("pickbus.cli.docs", "write the generated pages of the docs site (CLI reference, key table)"),
    "graph": ("pickbus.cli.graph", "check each compose profile's wiring (every input produced) and print the graph"),
    "certs": ("pickbus.cli.certs", "make the secure profile's CA, certificates, passwords and ACL"),
    "bench": ("pickbus.cli.bench", "benchmarks: pickbus bench <what> --json"),
    "world": ("pickbus.cli.world", "show the world config or the world for a seed"),
    "config": ("pickbus.cli.config", "a verb's effective settings and where each came from (flag, environment, default)"),
}


class OneLineParser(argparse.ArgumentParser):
    """A usage error is one line naming the problem (the usage itself is in ``--help``)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _load(verb: str) -> VerbModule:
    module_name, _ = VERBS[verb]
    return cast(VerbModule, importlib.import_module(module_name))


def verb_parser(verb: str, **kwargs: Any) -> tuple[VerbModule, OneLineParser]:
    """(the module of ``verb``, the parser ``pickbus <verb>`` runs with); ``kwargs`` go to the
    parser (e.g. ``formatter_class``). What main(), ``pickbus docs`` and ``pickbus config`` build."""
    mod = _load(verb)
    parser = OneLineParser(prog=f"pickbus {verb}", description=getattr(mod, "HELP", ""), **kwargs)
    mod.add_arguments(parser)
    return mod, parser


#: a folder: every verb's main thread runs under cProfile and writes ``<verb>-<pid>.prof`` there
#: (where the wall time of a lockstep match goes: ``pickbus bench speed --profile``)
PROFILE_ENV = "PICKBUS_PROFILE_DIR"


def _run_profiled(verb: str, mod: VerbModule, args: argparse.Namespace) -> int:
    import cProfile

    out = Path(os.environ[PROFILE_ENV])
    out.mkdir(parents=True, exist_ok=True)
    prof = cProfile.Profile()
    try:
        return int(prof.runcall(mod.run, args) or 0)
    finally:
        prof.dump_stats(str(out / f"{verb}-{os.getpid()}.prof"))


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    top = OneLineParser(
        prog="pickbus",
        description="pickbus: Panda pick-and-place cell over Zenoh. `pickbus VERB --help` for each verb.",
    )
    sub = top.add_subparsers(dest="verb", metavar="VERB")
    for name, (_, help_text) in VERBS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in VERBS:
        if argv and argv[0] not in ("-h", "--help"):
            top.error(f"unknown verb {argv[0]!r}; valid verbs: {', '.join(VERBS)}")
        top.print_help()
        return 0 if argv else 2
    verb = argv[0]
    mod, parser = verb_parser(verb)
    # verbs with free positional lists (e.g. `send joints 0 -0.7 ...`) allow options anywhere
    args = parser.parse_intermixed_args(argv[1:]) if getattr(mod, "INTERMIXED", False) else parser.parse_args(argv[1:])
    try:
        return _run_profiled(verb, mod, args) if os.environ.get(PROFILE_ENV) else int(mod.run(args) or 0)
    except (PickbusError, OSError) as exc:  # a bad file, config or bus: one line, no traceback
        if os.environ.get("PICKBUS_TRACEBACK"):
            raise
        print(f"pickbus {verb}: error: {exc}", file=sys.stderr)
        return 1


def entry() -> None:
    """Console-script entry: run the verb, flush, and leave without interpreter finalisation.

    Zenoh's native threads may still be parked in Python callbacks when the interpreter finalises;
    finalisation then unwinds them through Rust frames and the process aborts ("FATAL: exception
    not rethrown"). Every verb closes its sessions and files itself, so ending with ``os._exit``
    after flushing is both safe and deterministic.
    """
    try:
        rc = main()
    except KeyboardInterrupt:
        rc = 130
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        if exc.code is not None and not isinstance(exc.code, int):
            print(exc.code, file=sys.stderr)
    logging.shutdown()
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(rc)


if __name__ == "__main__":
    entry()
