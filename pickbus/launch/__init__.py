"""The local launcher: runs the service graph of ``compose.yaml`` as local processes.

``pickbus up`` (the embedded default), ``pickbus match``, ``pickbus demo`` and the tests run on it.

- :mod:`pickbus.launch.graph`: which compose file (``$PICKBUS_COMPOSE``, ``./compose.yaml``, the
  installed package's copy), compose parsing (commands, environments with ``${VAR}`` from the
  caller's environment and ``.env``, depends_on conditions, healthchecks, restart policies,
  profiles) and the selection of what to start.
- :mod:`pickbus.launch.mounts`: the host folders of compose's container paths (each service's
  volumes: ``/runs/`` is ``${PICKBUS_RUNS:-./runs}`` under the working directory).
- :mod:`pickbus.launch.supervisor`: :class:`Stack`, which starts services in dependency order,
  waits for their health conditions, restarts them by policy with backoff and stops them all.
- :mod:`pickbus.launch.procs`: process groups (no orphans), exit descriptions.
- :mod:`pickbus.launch.health`: waiting for a healthcheck.
- :mod:`pickbus.launch.logs`: the prefixed, coloured log stream.
"""

from pickbus.launch.graph import (HealthCheck, ServiceDef, default_compose_path, find_compose, load_graph,
                                  read_env_file, select, start_order)
from pickbus.launch.health import Interrupted, LaunchError
from pickbus.launch.logs import LogStream
from pickbus.launch.procs import describe_exit, interrupt_on_term, terminate, terminate_group
from pickbus.launch.supervisor import RestartPolicy, Running, Stack

__all__ = ["ServiceDef", "HealthCheck", "load_graph", "default_compose_path", "find_compose", "read_env_file", "select",
           "start_order", "Stack", "Running", "RestartPolicy", "LaunchError", "Interrupted", "LogStream",
           "terminate", "terminate_group", "describe_exit", "interrupt_on_term"]
