"""Compose volumes on the host: what a container path of ``compose.yaml`` means to the local launcher.

The commands and environments of ``compose.yaml`` name container paths (``/runs/``,
``/run/pickbus-secrets``, ``/run/pickbus-config/camera.yaml``), each the target of one of the
service's ``volumes``. The local launcher runs the service on the host, so it reads the same
``volumes`` and puts the host folder mounted there in place of the container path:

- a bind mount (``${PICKBUS_RUNS:-./runs}:/runs``): its source. A relative source is relative to
  the launcher's working directory (where ``pickbus up`` runs; docker resolves it against the
  compose file's folder, so from the checkout's root, where both are run, it is one folder; an
  installed wheel's copy of the file, in the package, likewise means the working directory);
  ``~`` is the home folder.
- a named volume (``secrets:/run/pickbus-secrets``): docker keeps it; the launcher uses the folder
  that the volume's ``x-pickbus-local`` names in the file's top-level ``volumes`` (relative: to the
  working directory), ``./NAME`` when it names none. A name the file does not declare is an error,
  as it is for docker.

An argument or environment value is rewritten when it is a mount's target or a path below it
(``/runs/`` -> ``<cwd>/runs/``, the trailing ``/`` kept); anything else stays as it is. Nothing is
created here: each service makes its own output folder, as it does in its container.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from pickbus.errors import ConfigError

__all__ = ["Mount", "LOCAL_KEY", "service_mounts", "to_host"]

#: the key of a top-level named volume that names its folder for the local launcher
LOCAL_KEY = "x-pickbus-local"


@dataclass(frozen=True)
class Mount:
    """One volume of a service: ``host`` (absolute) is mounted at ``target`` in its container."""

    host: Path
    target: str
    read_only: bool = False
    volume: str = ""   # the named volume's name; empty for a bind mount


def _is_path(source: str) -> bool:
    """A bind mount's source (compose: it starts with ``/``, ``.`` or ``~``), not a volume name."""
    return source.startswith(("/", ".", "~"))


def _host(source: str, workdir: Path) -> Path:
    p = Path(os.path.expanduser(source))
    return p if p.is_absolute() else (workdir / p).resolve()


def _parse(spec: Any, subst: Callable[[str], str], where: str) -> tuple[str, str, bool] | None:
    """``SOURCE:TARGET[:MODE]`` or the long form -> (source, target, read-only); None for an
    anonymous volume (a target alone) or a tmpfs."""
    if isinstance(spec, dict):
        if spec.get("type", "volume") not in ("volume", "bind") or not spec.get("source"):
            return None
        return subst(str(spec["source"])), subst(str(spec.get("target", ""))), bool(spec.get("read_only", False))
    parts = subst(str(spec)).split(":")
    if len(parts) == 1:
        return None
    if len(parts) > 3 or not parts[0] or not parts[1].startswith("/"):
        raise ConfigError(f"{where}: volume {spec!r}: use SOURCE:/TARGET[:ro]")
    return parts[0], parts[1], len(parts) == 3 and "ro" in parts[2].split(",")


def service_mounts(volumes: Iterable[Any], declared: Mapping[str, Any], subst: Callable[[str], str],
                   workdir: Path, where: str) -> tuple[Mount, ...]:
    """A service's ``volumes`` as host folders (see the module doc). ``declared``: the file's
    top-level ``volumes``; ``subst`` fills ``${VAR}``; ``where`` names the service in errors."""
    out = []
    for spec in volumes or ():
        parsed = _parse(spec, subst, where)
        if parsed is None:
            continue
        source, target, ro = parsed
        if _is_path(source):
            out.append(Mount(_host(source, workdir), target.rstrip("/") or "/", ro))
            continue
        if source not in declared:
            raise ConfigError(f"{where}: named volume {source!r} is not declared under the top-level volumes")
        local = (declared[source] or {}).get(LOCAL_KEY) if isinstance(declared[source], dict) else None
        out.append(Mount(_host(subst(str(local)) if local else f"./{source}", workdir), target.rstrip("/") or "/",
                         ro, source))
    return tuple(out)


def to_host(value: str, mounts: Iterable[Mount]) -> str:
    """``value`` with a mount's container path replaced by its host folder (the deepest target
    wins); unchanged when it names no mounted path."""
    for m in sorted(mounts, key=lambda m: len(m.target), reverse=True):
        if value == m.target:
            return str(m.host)
        if value.startswith(m.target + "/"):
            return str(m.host) + value[len(m.target):]
    return value
