"""The service graph of ``compose.yaml`` as the local launcher reads it.

Compose is the one source of truth for deployment: each service's ``command``, ``environment``
(``${VAR}``, ``${VAR:-default}``, ``${VAR:?message}`` substituted from the caller's environment and
the ``.env`` file), ``depends_on`` with its conditions, ``healthcheck``, ``restart`` policy,
``profiles`` and ``stop_grace_period``; its ``volumes`` give the container paths in commands,
environments and healthchecks their host folders (:mod:`pickbus.launch.mounts`: ``/runs/`` is
``./runs/`` under the working directory, or ``$PICKBUS_RUNS``). ``image``, ``build``, ``user`` and
networks are ignored.

Which file (:func:`find_compose`): ``$PICKBUS_COMPOSE``, else ``./compose.yaml`` in the working
directory, else the copy an installed wheel carries in this package (setup.py copies the
checkout's file in at build time, with its ``.env``); else a ConfigError naming the places looked.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

import yaml

from pickbus.errors import ConfigError
from pickbus.launch.mounts import Mount, service_mounts, to_host

__all__ = ["ServiceDef", "HealthCheck", "load_graph", "default_compose_path", "find_compose", "compose_places",
           "COMPOSE_FILE", "COMPOSE_ENV", "PACKAGED_DIR", "read_env_file", "select",
           "start_order", "duration_s"]

_VAR = re.compile(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(?::([-?])([^}]*))?\}")
_DURATION = re.compile(r"(\d+(?:\.\d+)?)(us|ms|s|m|h)")
_UNIT_S = {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0, "h": 3600.0}


#: the compose file the launcher reads (``pickbus up``, ``pickbus match``, ``pickbus demo``, ...)
COMPOSE_FILE = "compose.yaml"
#: the environment variable naming it (a path; wins over every other place)
COMPOSE_ENV = "PICKBUS_COMPOSE"
#: where an installed pickbus carries its copies of the checkout's compose files and ``.env``: this
#: package's folder (setup.py's build step copies them in; a source checkout has none here)
PACKAGED_DIR = Path(__file__).resolve().parent
#: the source checkout this package runs from (an editable install or PYTHONPATH; None in a wheel)
CHECKOUT_DIR: Path | None = (PACKAGED_DIR.parents[1] if (PACKAGED_DIR.parents[1] / "pyproject.toml").is_file()
                             and (PACKAGED_DIR.parents[1] / "pickbus").is_dir() else None)


def compose_places(name: str = COMPOSE_FILE, env: Mapping[str, str] | None = None, cwd: Path | None = None,
                   packaged: Path | None = None, checkout: Path | None = None) -> list[tuple[str, Path]]:
    """Where :func:`find_compose` looks for ``name``, in order, each with what it is:
    ``$PICKBUS_COMPOSE`` (``compose.yaml`` only, when set), ``./NAME`` in the working directory,
    the copy shipped inside the package, the source checkout the package runs from (``checkout``,
    default :data:`CHECKOUT_DIR`; none in an installed wheel)."""
    e = os.environ if env is None else env
    places: list[tuple[str, Path]] = []
    if name == COMPOSE_FILE and e.get(COMPOSE_ENV):
        places.append((f"${COMPOSE_ENV}", Path(e[COMPOSE_ENV])))
    places.append(("the working directory", (Path.cwd() if cwd is None else cwd) / name))
    places.append(("the package's copy", (PACKAGED_DIR if packaged is None else packaged) / name))
    src = CHECKOUT_DIR if checkout is None else checkout
    if src is not None:
        places.append(("the source checkout", src / name))
    return places


def find_compose(name: str = COMPOSE_FILE, env: Mapping[str, str] | None = None, cwd: Path | None = None,
                 packaged: Path | None = None, checkout: Path | None = None) -> Path:
    """The compose file to read: ``$PICKBUS_COMPOSE`` (for ``compose.yaml``; when set it must name a
    file), else ``./NAME`` in the working directory, else the package's copy (an installed wheel),
    else the source checkout's (an editable install run from another folder); else ConfigError
    listing the places looked. Relative host paths in the file (``./runs``,
    ``./config``, ``./secrets``) mean the working directory wherever the file was found
    (:mod:`pickbus.launch.mounts`)."""
    places = compose_places(name, env, cwd, packaged, checkout)
    if places[0][0] == f"${COMPOSE_ENV}":
        what, path = places[0]
        if not path.is_file():
            raise ConfigError(f"{what} names {path}: no such file")
        return path
    for _what, path in places:
        if path.is_file():
            return path
    looked = "; ".join(f"{p} ({what})" for what, p in places)
    raise ConfigError(f"{name} not found; looked in: {looked}. Run from the folder that holds it (a source "
                      f"checkout's root), set {COMPOSE_ENV}, or install pickbus from its wheel (which carries a copy)")


def default_compose_path() -> Path:
    """The launcher's ``compose.yaml``: :func:`find_compose` with this process's environment."""
    return find_compose()


def _subst(text: str, env: Mapping[str, str]) -> str:
    """``${VAR}``, ``${VAR:-default}`` and ``${VAR:?message}`` (ConfigError when VAR is unset or empty)."""
    def one(m: re.Match[str]) -> str:
        name, op, arg = m.group(1), m.group(2), m.group(3) or ""
        if op == "?" and not env.get(name):
            raise ConfigError(f"{name} is not set: {arg}")
        return env.get(name, arg if op == "-" else "")

    return _VAR.sub(one, text)


def duration_s(value: Any, default_s: float) -> float:
    """A compose duration (``30s``, ``1m30s``, ``500ms``, or a bare number of seconds) in seconds."""
    if value is None:
        return default_s
    if isinstance(value, (int, float)):
        return float(value)
    text = str(value).strip()
    parts = _DURATION.findall(text)
    if not parts or "".join(n + u for n, u in parts) != text:
        raise ConfigError(f"bad duration {value!r}: use e.g. 30s, 1m30s, 500ms")
    return sum(float(n) * _UNIT_S[u] for n, u in parts)


def read_env_file(path: Path) -> dict[str, str]:
    """``KEY=VALUE`` lines of a compose ``.env`` file (``#`` comments, optional quotes)."""
    out: dict[str, str] = {}
    for n, line in enumerate(path.read_text().splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        key, eq, value = line.partition("=")
        if not eq or not key.strip():
            raise ConfigError(f"{path}:{n}: expected KEY=VALUE, got {line!r}")
        value = value.strip()
        if len(value) >= 2 and value[0] == value[-1] and value[0] in "'\"":
            value = value[1:-1]
        out[key.strip()] = value
    return out


@dataclass(frozen=True)
class HealthCheck:
    """A compose healthcheck: ``argv`` (``test`` without ``CMD``; empty: none) and its timings, wall s."""

    argv: tuple[str, ...] = ()
    interval_s: float = 30.0
    timeout_s: float = 30.0
    retries: int = 3
    start_period_s: float = 0.0

    @property
    def patience_s(self) -> float:
        """How long a dependant waits for it to pass: the start period, then ``retries`` intervals."""
        return self.start_period_s + self.retries * (self.interval_s + self.timeout_s)


@dataclass(frozen=True)
class ServiceDef:
    """One compose service as the launcher sees it (``image``/``build`` are ignored).

    depends_on: the services it needs, in file order; conditions: each one's compose condition
    (``service_started`` for the short list form, ``service_healthy``, ...); healthcheck: the probe's
    argv (compose's ``test`` without ``CMD``), empty if none; restart: the compose restart policy;
    health: the whole healthcheck with its timings; stop_grace_s: SIGTERM to SIGKILL, wall s;
    mounts: its volumes as host folders (already put in place of their container paths above).
    """

    name: str
    command: tuple[str, ...]
    environment: Mapping[str, str]
    depends_on: tuple[str, ...]
    profiles: tuple[str, ...] = ()
    conditions: Mapping[str, str] = field(default_factory=dict)
    healthcheck: tuple[str, ...] = ()
    restart: str = "no"
    health: HealthCheck = field(default_factory=HealthCheck)
    stop_grace_s: float = 10.0
    mounts: tuple[Mount, ...] = ()


def _depends(dep: Any) -> dict[str, str]:
    """``depends_on`` in either compose form -> {service: condition}."""
    if isinstance(dep, dict):
        return {str(k): str((v or {}).get("condition", "service_started")) for k, v in dep.items()}
    return {str(d): "service_started" for d in dep or ()}


def _health(check: Any, env: Mapping[str, str], host: Callable[[str], str]) -> HealthCheck:
    test = check.get("test") if isinstance(check, dict) and not check.get("disable") else None
    if not (isinstance(test, list) and test and test[0] in ("CMD", "CMD-SHELL")):
        return HealthCheck()
    argv = test[1:] if test[0] == "CMD" else ["sh", "-c", " ".join(map(str, test[1:]))]
    return HealthCheck(tuple(host(_subst(str(a), env)) for a in argv), duration_s(check.get("interval"), 30.0),
                       duration_s(check.get("timeout"), 30.0), int(check.get("retries", 3)),
                       duration_s(check.get("start_period"), 0.0))


def load_graph(path: Path | None = None, env: Mapping[str, str] | None = None,
               workdir: Path | None = None) -> dict[str, ServiceDef]:
    """Parse compose.yaml into service definitions (YAML anchors and merge keys resolved); ``env``
    (default: this process's environment) fills the ``${VAR}`` references; relative volume
    sources are relative to ``workdir`` (default: the working directory)."""
    p = path or default_compose_path()
    if not p.is_file():
        raise ConfigError(f"compose file not found: {p}")
    doc = yaml.safe_load(p.read_text())
    e = dict(os.environ if env is None else env)
    services = doc.get("services") if isinstance(doc, dict) else None
    if not isinstance(services, dict):
        raise ConfigError(f"{p}: no 'services' mapping")
    declared = doc.get("volumes") or {}
    if not isinstance(declared, dict):
        raise ConfigError(f"{p}: top-level 'volumes' must be a mapping")
    cwd = Path.cwd() if workdir is None else workdir
    out: dict[str, ServiceDef] = {}
    for name, s in services.items():
        cmd = s.get("command")
        if not isinstance(cmd, list) or not cmd:
            raise ConfigError(f"{p}: service {name!r} needs a command list")
        mounts = service_mounts(s.get("volumes") or (), declared, lambda t: _subst(t, e), cwd,
                                f"{p}: service {name!r}")

        def host(text: str, mounts: tuple[Mount, ...] = mounts) -> str:
            return to_host(text, mounts)

        envs = {str(k): host(_subst(str(v), e)) for k, v in (s.get("environment") or {}).items()}
        dep = _depends(s.get("depends_on"))
        health = _health(s.get("healthcheck"), e, host)
        out[name] = ServiceDef(name, tuple(host(_subst(str(c), e)) for c in cmd), envs, tuple(dep),
                               tuple(s.get("profiles") or ()), dep, health.argv, str(s.get("restart", "no")),
                               health, duration_s(s.get("stop_grace_period"), 10.0), mounts)
    for name, svc in out.items():
        unknown = [d for d in svc.depends_on if d not in out]
        if unknown:
            raise ConfigError(f"{p}: service {name!r} depends on undefined service(s) {unknown}")
    return out


def _names(values: Iterable[str] | None) -> list[str]:
    """``["a,b", "c"]`` -> ``["a", "b", "c"]`` (repeated and comma-separated flags)."""
    return [n.strip() for v in values or () for n in v.split(",") if n.strip()]


def start_order(graph: Mapping[str, ServiceDef], names: Sequence[str]) -> list[str]:
    """``names`` and everything they depend on, each after its dependencies (file order otherwise)."""
    unknown = [n for n in names if n not in graph]
    if unknown:
        raise ConfigError(f"unknown service(s) {unknown}; valid: {', '.join(graph)}")
    order: list[str] = []
    visiting: set[str] = set()

    def visit(n: str) -> None:
        if n in order:
            return
        if n in visiting:
            raise ConfigError(f"dependency cycle through {n!r}")
        visiting.add(n)
        for d in graph[n].depends_on:
            visit(d)
        order.append(n)

    for n in names:
        visit(n)
    return order


def select(graph: Mapping[str, ServiceDef], profiles: Iterable[str] = (), only: Iterable[str] | None = None,
           exclude: Iterable[str] | None = None) -> list[str]:
    """The services ``docker compose --profile P up [SERVICE...]`` would start, in start order.

    Without ``only``: every service without profiles plus those in one of ``profiles``. With
    ``only``: those services and what they depend on, whatever their profiles. ``exclude`` is taken
    out last (a dependency left out is expected to run elsewhere: its health is still waited on).
    Names may be comma-separated.
    """
    active = set(_names(profiles))
    wanted = _names(only)
    if wanted:
        names = start_order(graph, wanted)
    else:
        names = start_order(graph, [n for n, s in graph.items() if not s.profiles or active & set(s.profiles)])
    drop = _names(exclude)
    unknown = [n for n in drop if n not in graph]
    if unknown:
        raise ConfigError(f"unknown service(s) {unknown}; valid: {', '.join(graph)}")
    return [n for n in names if n not in drop]
