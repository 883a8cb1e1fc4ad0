"""The declared wiring of every service, checked against the deployments of ``compose.yaml``.

Job: :data:`REGISTRY` is the explicit list of the services' declarations (:class:`Wiring`, one
``WIRING`` beside each entry point: ``services/<name>/wiring.py``, ``bridge/sim/wiring.py``,
``bridge/real/wiring.py``, ``pickbus/cli/router.py``, ``pickbus/cli/certs.py``), by the verb a compose
service runs. :func:`wire` takes one deployment (compose profiles started together, as the launcher
selects them: :func:`pickbus.launch.graph.select`), binds each started service to its declaration
and arms, and links every input to the started services that output it; an input nobody outputs is
:class:`Missing` (``pickbus graph --check`` fails on it, tests/unit/test_graph.py too).

Inputs: ``compose.yaml`` (its services through :func:`pickbus.launch.graph.load_graph`, and the
deployments to check in its ``x-pickbus-deployments``: each profile list with the variables it needs)
and the declarations. Outputs: :class:`Wired` per deployment (instances, links, missing inputs).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from bridge.real import wiring as gateway
from bridge.sim import wiring as sim
from pickbus.bus import keys
from pickbus.bus.keys import KeySpec
from pickbus.bus.wiring import Wiring
from pickbus.cli import certs, router
from pickbus.errors import ConfigError
from pickbus.launch.graph import ServiceDef, load_graph, select
from services.camera import wiring as camera
from services.gripper import wiring as gripper
from services.kinematics import wiring as kinematics
from services.perception import wiring as perception
from services.recorder import wiring as recorder
from services.referee import wiring as referee
from services.strategy import wiring as strategy
from services.viewer import wiring as viewer

__all__ = ["REGISTRY", "Deployment", "Instance", "Link", "Missing", "Wired", "deployments", "instances", "link", "wire",
           "DEFAULT_ARM"]

#: verb of ``pickbus <verb>`` -> the declaration beside its entry point. The one place a
#: declaration is registered (a compose service running a verb not listed here fails the check).
REGISTRY: dict[str, Wiring] = {
    "router": router.WIRING,
    "sim": sim.WIRING,
    "gateway": gateway.WIRING,
    "camera": camera.WIRING,
    "kinematics": kinematics.WIRING,
    "gripper": gripper.WIRING,
    "perception": perception.WIRING,
    "strategy": strategy.WIRING,
    "referee": referee.WIRING,
    "record": recorder.WIRING,
    "view": viewer.WIRING,
    "certs": certs.WIRING,
}

#: the arm of a service that names none (every verb's ``--arm`` / ``--team`` / ``PICKBUS_TEAMS`` default)
DEFAULT_ARM = "blue"
_ARM_FLAGS = ("--arm", "--team", "--arms", "--teams")
_ARM_VARS = ("PICKBUS_ARM", "PICKBUS_TEAM", "PICKBUS_TEAMS")
DEPLOYMENTS_KEY = "x-pickbus-deployments"


@dataclass(frozen=True)
class Deployment:
    """Compose profiles started together (``only``: those services and their dependencies, as
    ``docker compose run``), with the variables the deployment needs (``PICKBUS_TEAMS=red,blue``)."""

    profiles: tuple[str, ...] = ()
    environment: Mapping[str, str] = field(default_factory=dict)
    only: tuple[str, ...] = ()

    @property
    def name(self) -> str:
        """``match,red`` (as ``COMPOSE_PROFILES`` spells it); ``run certs`` for a one-shot."""
        return f"run {','.join(self.only)}" if self.only else ",".join(self.profiles) or "(no profile)"


@dataclass(frozen=True)
class Instance:
    """A started compose service bound to its declaration: ``identity`` is its bus name (PICKBUS_NAME,
    else the service's name), ``arms`` the arms its ``{arm}`` rows are for."""

    service: str
    identity: str
    verb: str
    arms: tuple[str, ...]
    wiring: Wiring

    def outputs(self, row: KeySpec, arm: str | None) -> bool:
        """True if it outputs ``row`` (for ``arm``, when the row is arm-bound)."""
        return row in self.wiring.outputs and (arm is None or arm in self.arms)


@dataclass(frozen=True)
class Link:
    """``producer`` outputs ``row`` (for ``arm``) and ``consumer`` needs it (``optional``: reads it
    when present)."""

    producer: str
    consumer: str
    row: KeySpec
    arm: str | None
    optional: bool = False


@dataclass(frozen=True)
class Missing:
    """A required input of ``service`` (``row``, for ``arm`` when the row is arm-bound) that no
    started service of ``deployment`` outputs."""

    deployment: str
    service: str
    row: KeySpec
    arm: str | None

    def __str__(self) -> str:
        key = self.row.template.replace("{cell}", "<cell>").replace("{arm}", self.arm or "<arm>")
        return (f"profile {self.deployment}: {self.service} needs {self.row.name} ({key}) and no service of "
                f"the profile outputs it")


@dataclass(frozen=True)
class Wired:
    """One deployment's graph: the started services in start order, their links, the missing inputs."""

    deployment: Deployment
    instances: tuple[Instance, ...]
    links: tuple[Link, ...]
    missing: tuple[Missing, ...]


def deployments(path: Path) -> list[Deployment]:
    """The deployments ``compose.yaml`` lists under ``x-pickbus-deployments``."""
    doc = yaml.safe_load(path.read_text())
    items = doc.get(DEPLOYMENTS_KEY) if isinstance(doc, dict) else None
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{path}: no {DEPLOYMENTS_KEY} list (the profiles `pickbus graph` checks)")
    return [_deployment(item, f"{path}: {DEPLOYMENTS_KEY}[{n}]") for n, item in enumerate(items)]


def _deployment(item: Any, where: str) -> Deployment:
    if not isinstance(item, dict) or not (item.get("profiles") or item.get("only")):
        raise ConfigError(f"{where}: expected a mapping with profiles (a list) or only (services)")
    env = item.get("environment") or {}
    return Deployment(tuple(str(p) for p in item.get("profiles") or ()), {str(k): str(v) for k, v in env.items()},
                      tuple(str(s) for s in item.get("only") or ()))


def _arms(svc: ServiceDef) -> tuple[str, ...]:
    """The arms a service is for: its ``--arm`` / ``--team`` flag, else PICKBUS_ARM / _TEAM / _TEAMS."""
    cmd = list(svc.command)
    value = next((cmd[i + 1] for i, c in enumerate(cmd[:-1]) if c in _ARM_FLAGS), None)
    if value is None:
        value = next((svc.environment[v] for v in _ARM_VARS if svc.environment.get(v)), DEFAULT_ARM)
    arms = tuple(a.strip() for a in value.split(",") if a.strip())
    bad = [a for a in arms if a not in keys.ARMS]
    if bad or not arms:
        raise ConfigError(f"service {svc.name!r}: arms {value!r}; valid: {', '.join(keys.ARMS)}")
    return arms


def instances(graph: Mapping[str, ServiceDef], names: list[str]) -> list[Instance]:
    """The services ``names`` of ``graph`` bound to their declarations (ConfigError for a service that
    runs no ``pickbus`` verb, or one with no declaration in :data:`REGISTRY`)."""
    out = []
    for name in names:
        svc = graph[name]
        verb = svc.command[1] if len(svc.command) > 1 and Path(svc.command[0]).name == "pickbus" else ""
        if verb not in REGISTRY:
            raise ConfigError(f"service {name!r} runs {' '.join(svc.command)!r}: no declared wiring for that "
                              f"verb (pickbus/launch/wiring.py REGISTRY: {', '.join(REGISTRY)})")
        w = REGISTRY[verb]
        arms = _arms(svc) if any("{arm}" in r.template for r in (*w.reads, *w.outputs)) else ()
        out.append(Instance(name, svc.environment.get("PICKBUS_NAME") or name, verb, arms, w))
    return out


def _bound(row: KeySpec, inst: Instance) -> tuple[str | None, ...]:
    """The arms a row of ``inst`` is for: each of its arms, or None for a row with no arm."""
    return inst.arms if "{arm}" in row.template else (None,)


def link(deployment: Deployment, started: list[Instance]) -> Wired:
    """Link every declared input of ``started`` to the other started services that output it; a
    required one that none outputs is missing (the recorder's ``reads_all`` links nothing)."""
    links: list[Link] = []
    missing: list[Missing] = []
    for consumer in started:
        for row in consumer.wiring.reads:
            optional = row not in consumer.wiring.inputs
            for arm in _bound(row, consumer):
                producers = [p.service for p in started if p is not consumer and p.outputs(row, arm)]
                links += [Link(p, consumer.service, row, arm, optional) for p in producers]
                if not producers and not optional:
                    missing.append(Missing(deployment.name, consumer.service, row, arm))
    return Wired(deployment, tuple(started), tuple(links), tuple(missing))


def wire(path: Path, deployment: Deployment, env: Mapping[str, str] | None = None) -> Wired:
    """One deployment of the compose file ``path``: ``env`` (default none: compose's own defaults)
    overridden by the deployment's variables fills the ``${VAR}`` references."""
    graph = load_graph(path, {**(env or {}), **deployment.environment})
    names = select(graph, deployment.profiles, deployment.only or None)
    return link(deployment, instances(graph, names))
