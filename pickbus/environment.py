"""Every ``PICKBUS_*`` environment variable pickbus reads, in one table, and the check against typos.

:data:`VARIABLES` names each variable with what it sets and who reads it. A service reads the
environment once, at its start, into its typed settings (:mod:`pickbus.settings`: most variables
set a flag's value when the flag is not given; ``pickbus VERB --help`` names them); :func:`check` refuses a ``PICKBUS_*`` name that is not in the table (a typo
such as ``PICKBUS_POLCY`` would otherwise be ignored silently) with the closest valid names, so
every service and the router fail at once with a clear error instead. ``pickbus config VERB``
prints a verb's effective settings and where each came from (:mod:`pickbus.cli.config`).

The table is checked against the code and the compose files (``tests/unit/test_environment.py``):
a variable read anywhere is listed here.
"""

from __future__ import annotations

import contextlib
import difflib
import os
from typing import Iterator, Mapping

from pickbus.errors import ConfigError

__all__ = ["VARIABLES", "PREFIX", "unknown", "check", "replaced", "without_ours", "milliseconds"]

PREFIX = "PICKBUS_"

#: name -> what it sets (and who reads it). Keep it sorted.
VARIABLES: Mapping[str, str] = {
    "PICKBUS_ARM": "the arm (red | blue) of an arm's service: perception, camera",
    "PICKBUS_BASE_IMAGE": "compose: the base image pickbus's image is built on",
    "PICKBUS_CACHE": "the folder of downloaded assets and tools (robot model, franky-sim, Toxiproxy)",
    "PICKBUS_CAMERA_CALIBRATION": "a camera calibration file (perception, camera)",
    "PICKBUS_CAMERA_DEMAND": "the sim renders the arm cameras on demand (auto | on | off)",
    "PICKBUS_CAMERA_ENCODING": "the sim's arm camera images: rgb8 | jpeg | png (jpeg for a slow link between hosts)",
    "PICKBUS_CAMERA_SOURCE": "the real camera's source: a device, file or URL (camera)",
    "PICKBUS_CELL": "the cell name: the key prefix every service of one cell shares",
    "PICKBUS_CI_DURATION": "CI: the compose stage's match length, s",
    "PICKBUS_CI_KEEP_DAEMON": "CI: leave dockerd running after the compose stage",
    "PICKBUS_CI_LOGS": "CI: where the compose stage writes its logs",
    "PICKBUS_CI_POLICY": "CI: the compose stage's strategy policy",
    "PICKBUS_CLOCK": "the clock mode: realtime | lockstep",
    "PICKBUS_COMMAND_LOG": "the sim writes every command it takes to this file (determinism hashes)",
    "PICKBUS_COMPOSE": "the compose file `pickbus up` / `match` read (default ./compose.yaml, then the package's)",
    "PICKBUS_COMPUTE_COST": "the sim time a decision costs under lockstep: zero | fixed:S | measured[:K]",
    "PICKBUS_CONFIG_DIR": "compose: the host folder mounted as /run/pickbus-config (the gateway's config)",
    "PICKBUS_COURSE_GATE": "course: 0 starts the match without waiting for the script's ENTER",
    "PICKBUS_COURSE_PARAMS": "course: the rospy parameters of the script (JSON)",
    "PICKBUS_COURSE_REPORT": "course: where the script's host writes its exit report (JSON)",
    "PICKBUS_COURSE_ROOT": "course: the solution's repository root (its lib/ and core/)",
    "PICKBUS_COURSE_TIME": "course: bus | wall, the time the script's time.* calls read",
    "PICKBUS_DURATION": "the match length, s (referee, strategy, match)",
    "PICKBUS_EXIT_ON_FINAL": "the referee exits after its final score (1 | 0)",
    "PICKBUS_FAULTS": "fault points to arm, comma-separated (pickbus.faults)",
    "PICKBUS_GATEWAY_CONFIG": "the libfranka gateway's config file",
    "PICKBUS_GATEWAY_CONTROL": "the gateway's 1 kHz loop: process | thread",
    "PICKBUS_GATEWAY_RT_PRIORITY": "the gateway control loop's real-time priority (SCHED_FIFO)",
    "PICKBUS_GIT_REVISION": "the source revision a recording names (else read from git)",
    "PICKBUS_HOST": "compose.two-host.yaml: this host's role, robot | compute",
    "PICKBUS_IDENTITY": "the identity a process authenticates as under the secure profile",
    "PICKBUS_JPEG_QUALITY": "the JPEG quality of the sim's jpeg camera images, 1-100",
    "PICKBUS_LAST_EXIT": "launcher: how the previous run of a restarted service ended",
    "PICKBUS_LAUNCHER_PID": "launcher: its pid (a service stops when its launcher is gone)",
    "PICKBUS_LEASE": "the service that holds an arm's lease (sim, gateway)",
    "PICKBUS_LISTEN": "the endpoints a router or peer listens on",
    "PICKBUS_LOCKSTEP_HEARTBEAT": "lockstep: sim s between barrier steps when no participant asks for one sooner (default 1.0)",
    "PICKBUS_LOCKSTEP_GRACE": "wall s a silent lockstep participant holds the clock before it is dropped",
    "PICKBUS_LOCKSTEP_PARTICIPANTS": "the lockstep barrier's participants ({arm} for each arm)",
    "PICKBUS_LOCKSTEP_TRACE": "a file prefix: each participant traces its releases and markers (debugging)",
    "PICKBUS_LOG_FORMAT": "json | text",
    "PICKBUS_LOG_LEVEL": "debug | info | warning | error",
    "PICKBUS_MID_CAMERA": "the sim renders the course's fixed middle camera (1 | 0)",
    "PICKBUS_NAME": "a service instance's name (liveliness token, status key)",
    "PICKBUS_NEEDS": "the services a service depends on (DEGRADED while one is gone)",
    "PICKBUS_PACE": "realtime pacing of the sim: none | perception",
    "PICKBUS_PASSWORD": "the secure profile's password of this identity",
    "PICKBUS_PASSWORD_FILE": "a file holding that password",
    "PICKBUS_PEER": "compose.two-host.yaml: the other host's router endpoint",
    "PICKBUS_POLICY": "the strategy's policy: static | periodic | predictive",
    "PICKBUS_POLICY_BLUE": "compose: the blue strategy's policy",
    "PICKBUS_POLICY_RED": "compose: the red strategy's policy",
    "PICKBUS_PROFILE_DIR": "every verb runs under cProfile and writes its profile here",
    "PICKBUS_QOS": "off: every key at the default priority (the traffic classes off)",
    "PICKBUS_REALISM": "the sim's realism: off | typical | harsh",
    "PICKBUS_RECORD_KEYS": "the key expressions the recorder records",
    "PICKBUS_RECORD_OUTPUT": "the recorder's output file or folder",
    "PICKBUS_RECORD_QUEUE_MB": "the recorder's write queue, MB",
    "PICKBUS_RECORD_TIME": "the recorder's log time: auto | sim | wall",
    "PICKBUS_RESTARTS": "launcher: how often a service was restarted",
    "PICKBUS_ROBOT_IP": "the real robot's address (gateway)",
    "PICKBUS_ROBOT_MODEL": "the real robot's model: panda | fr3 (gateway)",
    "PICKBUS_ROUTER": "the router endpoint(s) a service connects to",
    "PICKBUS_ROUTER_LISTEN": "compose: where the routers listen",
    "PICKBUS_ROUTER_PEERS": "the other routers a router connects to (a cell across hosts)",
    "PICKBUS_RUNS": "the folder recordings go to (compose's /runs)",
    "PICKBUS_RUN_DIR": "the launcher's control sockets (default /tmp/pickbus-<uid>)",
    "PICKBUS_SECRETS": "the secure profile's folder of certificates and passwords",
    "PICKBUS_SEED": "the world seed",
    "PICKBUS_LEASE_HEARTBEAT_MS": "a lease holder's heartbeat period (ms; 0: none, the default); the bridge brakes after 3 missed (the two-host strategy: 50)",
    "PICKBUS_LINK_LEASE_MS": "the Zenoh transport lease (ms): a link silent this long is closed (default Zenoh's 10000; the two-host routers: 1000)",
    "PICKBUS_RUN_AS": "compose: the uid:gid the recorder's container runs as, e.g. $(id -u):$(id -g) (default the image's user)",
    "PICKBUS_SHARED_MEMORY": "0: Zenoh's shared-memory transport off (on by default: on one machine it carries large samples past the network, a link proxy included)",
    "PICKBUS_SIM_DURATION": "the sim stops after this much sim time, s",
    "PICKBUS_SPEED": "the sim's realtime speed: a factor, or max",
    "PICKBUS_STATE_DECIMATION": "the sim publishes every Nth joint state",
    "PICKBUS_STRATEGY": "a match's strategy label (recorder metadata)",
    "PICKBUS_TEAM": "the strategy's team: red | blue",
    "PICKBUS_TEAMS": "the teams of a match, comma-separated",
    "PICKBUS_TLS_CA": "the secure profile's CA certificate",
    "PICKBUS_TLS_CERT": "this identity's certificate",
    "PICKBUS_TLS_KEY": "this identity's private key",
    "PICKBUS_TOXIPROXY": "the toxiproxy-server binary the link rig runs (default: the one make toxiproxy built)",
    "PICKBUS_TRACEBACK": "a verb's error shows its traceback",
    "PICKBUS_USER": "the secure profile's user of this identity",
    "PICKBUS_VIEW_HOST": "the viewer's listen address",
    "PICKBUS_VIEW_IMAGE_HZ": "camera images per camera and bus second the viewer forwards",
    "PICKBUS_VIEW_PORT": "the viewer's WebSocket port",
    "PICKBUS_WAIT_FOR": "the services the sim waits for before sim time starts",
    "PICKBUS_WORLD": "the world config file (default the packaged challenge world)",
    "PICKBUS_ZENOH_MODE": "client | peer | router",
}


def unknown(environ: Mapping[str, str] | None = None) -> list[str]:
    """The ``PICKBUS_*`` names of ``environ`` (default: this process's) that pickbus does not read."""
    env = os.environ if environ is None else environ
    return sorted(n for n in env if n.startswith(PREFIX) and n not in VARIABLES)


def check(environ: Mapping[str, str] | None = None) -> None:
    """ConfigError naming every unknown ``PICKBUS_*`` variable with the closest valid names."""
    bad = unknown(environ)
    if not bad:
        return
    parts = []
    for n in bad:
        close = difflib.get_close_matches(n, list(VARIABLES), n=2, cutoff=0.75)
        parts.append(f"{n}" + (f" (did you mean {' or '.join(close)}?)" if close else ""))
    raise ConfigError(f"unknown environment variable{'s' if len(bad) > 1 else ''} {', '.join(parts)}: pickbus "
                      f"reads none of them (the valid names: `pickbus config --variables`)")


@contextlib.contextmanager
def replaced(env: Mapping[str, str]) -> Iterator[None]:
    """This process's environment is ``env`` meanwhile (e.g. to build a verb's parser, whose defaults
    come from it), then what it was."""
    saved = dict(os.environ)
    os.environ.clear()
    os.environ.update(env)
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


def without_ours(environ: Mapping[str, str] | None = None) -> dict[str, str]:
    """``environ`` (default: this process's) without its ``PICKBUS_*`` variables."""
    env = os.environ if environ is None else environ
    return {k: v for k, v in env.items() if not k.startswith(PREFIX)}


def milliseconds(name: str, environ: Mapping[str, str] | None = None) -> int:
    """The variable ``name`` as a whole number of milliseconds >= 0 (unset or empty: 0);
    ConfigError naming it otherwise."""
    raw = (os.environ if environ is None else environ).get(name, "").strip()
    try:
        ms = int(raw) if raw else 0
    except ValueError:
        raise ConfigError(f"{name}={raw!r}: not an integer (ms)") from None
    if ms < 0:
        raise ConfigError(f"{name}={ms}: must be >= 0")
    return ms
