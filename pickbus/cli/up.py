"""``pickbus up``: run the cell of ``compose.yaml`` as local processes (the embedded default).

The same services ``docker compose up`` would start (``image``/``build`` ignored), in dependency
order, each after its ``service_healthy`` dependencies pass their healthcheck, restarted by their
``restart`` policy (``no``, ``on-failure``, ``always``; exponential backoff from 0.5 s to 30 s),
every line of every service on stdout prefixed with its name, in its colour. Container paths
mean host folders under the working directory (:mod:`pickbus.launch.mounts`): the recorder of the
``record`` profile writes ``./runs/<cell>-<UTC time>.mcap``, or into ``$PICKBUS_RUNS``. Ctrl-C or SIGTERM
stops them all in reverse order (SIGTERM to each process group, SIGKILL after its
``stop_grace_period``), a second Ctrl-C kills them at once; no process is left behind.

The compose file: ``--file``, else ``$PICKBUS_COMPOSE``, else ``./compose.yaml``, else the copy
an installed wheel carries (:func:`pickbus.launch.graph.find_compose`).

Profiles: ``--profile`` (repeatable), else ``COMPOSE_PROFILES`` from the environment or the env
file (``.env`` beside the compose file sets ``sim``). ``--only`` starts just those services and
what they depend on; ``--except`` leaves services out (a dependency left out is expected to run
elsewhere: its health is still waited for). Exit code: 0 after a stop by signal; with
``--exit-code-from SERVICE``, that service's when it exits; when every service has exited for
good, 0 if all exited 0, else 1.
"""

from __future__ import annotations

import argparse
import os
import signal
import threading
import types
from pathlib import Path

from pickbus.launch import Interrupted, LaunchError, LogStream, Stack, default_compose_path, load_graph, read_env_file
from pickbus.launch import select
from pickbus.launch.control import ControlServer

HELP = "Run the cell of compose.yaml as local processes: dependency order, health waits, restart policies, one log."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--profile", action="append", default=None, metavar="P",
                        help="compose profile to enable (repeatable or comma-separated; default: COMPOSE_PROFILES)")
    parser.add_argument("--only", action="append", default=None, metavar="SERVICE",
                        help="start only these services and their dependencies (repeatable or comma-separated)")
    parser.add_argument("--except", dest="exclude", action="append", default=None, metavar="SERVICE",
                        help="leave these services out (repeatable or comma-separated)")
    parser.add_argument("--env-file", default=None, metavar="F",
                        help="variables for ${VAR} in the compose file (default: .env beside it); the "
                             "environment wins over the file")
    parser.add_argument("-f", "--file", default=None,
                        help="compose file (default: $PICKBUS_COMPOSE, else ./compose.yaml, else the installed "
                             "package's copy)")
    parser.add_argument("--router", default=None, metavar="ENDPOINT",
                        help="run the cell's router on this endpoint instead of compose's (e.g. tcp/127.0.0.1:7448)")
    parser.add_argument("--logs", default=None, metavar="DIR", help="also write each service's output to DIR/<name>.log")
    parser.add_argument("--log-format", default="text", choices=("text", "json"),
                        help="the services' log format on the stream (default %(default)s; compose's is json)")
    parser.add_argument("--no-color", dest="colour", action="store_false", default=None,
                        help="no colours (default: colours when stdout is a terminal)")
    parser.add_argument("--exit-code-from", default=None, metavar="SERVICE",
                        help="stop everything when SERVICE exits for good and return its exit code")


def _variables(compose: Path, env_file: str | None) -> dict[str, str]:
    """What ``${VAR}`` sees: the env file's values, overridden by this process's environment."""
    path = Path(env_file) if env_file else compose.parent / ".env"
    if env_file and not path.is_file():
        raise SystemExit(f"env file not found: {path}")
    values = read_env_file(path) if path.is_file() else {}
    return {**values, **os.environ}


def run(args: argparse.Namespace) -> int:
    compose = Path(args.file) if args.file else default_compose_path()
    variables = _variables(compose, args.env_file)
    graph = load_graph(compose, variables)
    profiles = args.profile or [variables.get("COMPOSE_PROFILES", "")]
    names = select(graph, profiles, args.only, args.exclude)
    if args.exit_code_from and args.exit_code_from not in names:
        raise SystemExit(f"--exit-code-from {args.exit_code_from}: not among the services started ({', '.join(names)})")
    console = LogStream(colour=args.colour)
    stack = Stack(args.router, Path(args.logs) if args.logs else None, graph, supervise=True, console=console)
    stop = threading.Event()
    signals = [0]

    def on_signal(signum: int, frame: types.FrameType | None) -> None:
        signals[0] += 1
        if signals[0] == 1:
            console.say(f"{signal.Signals(signum).name}: stopping every service (again to kill them at once)")
            stop.set()
            stack.abort()
        else:
            console.say(f"{signal.Signals(signum).name}: killing every service")
            stack.kill_all()

    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, on_signal)
    chosen = "--only" if args.only else f"profiles: {','.join(p for p in profiles if p) or 'none'}"
    console.say(f"starting {', '.join(names)} ({chosen})")
    rc = 0
    # `pickbus swap SERVICE --set K=V` talks to this launcher through its control socket
    control = ControlServer(stack, variables.get("PICKBUS_CELL") or "default", args.router).__enter__()
    try:
        stack.start(names, {n: {"PICKBUS_LOG_FORMAT": args.log_format} for n in names})
        console.say("every service started; Ctrl-C stops them")
        while not stop.wait(0.5):
            if args.exit_code_from and stack.finished(args.exit_code_from):
                run_ = stack.find(args.exit_code_from)
                code = run_.exits[-1] if run_ is not None and run_.exits else 1
                rc = code if code >= 0 else 128 - code  # killed by signal N: 128 + N, as a shell says
                break
            if not stack.active():
                ends = [r.exits[-1] for r in stack.running if r.exits]
                console.say("every service has exited")
                rc = 0 if all(c == 0 for c in ends) else 1
                break
    except Interrupted:
        pass
    except LaunchError as exc:
        console.say(f"error: {exc}")
        rc = 1
    finally:
        control.__exit__()
        stack.stop()
        console.say("stopped")
    return rc
