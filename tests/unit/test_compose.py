"""compose.yaml, read as a file: the wiring the containers rely on (host network on loopback,
healthchecks through `pickbus health`, the match's start barrier, lease and pacing, the recorder's
runs folder) is present in the file itself. docker-compose's own validation of it:
tests/system/test_compose.py."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from pickbus.launch import load_graph

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "compose.yaml"


def _services() -> dict[str, Any]:
    doc = yaml.safe_load(COMPOSE.read_text())
    services = doc["services"]
    assert isinstance(services, dict)
    return services


def test_every_container_is_on_the_host_network_and_talks_to_loopback() -> None:
    for name, svc in _services().items():
        assert svc.get("network_mode") == "host", name
        assert svc["build"]["network"] == "host", name
        for var in ("PICKBUS_ROUTER", "PICKBUS_LISTEN"):
            if var in svc["environment"]:
                assert svc["environment"][var].startswith("tcp/127.0.0.1:"), (name, var)


def test_dependencies_wait_for_health_probed_by_pickbus_health() -> None:
    graph = load_graph(COMPOSE, env={})
    for name, svc in graph.items():
        assert svc.healthcheck[:3] == ("pickbus", "health", svc.environment.get("PICKBUS_NAME", name)), name
        for dep, condition in svc.conditions.items():
            assert dep in graph, (name, dep)
            assert condition == "service_healthy", (name, dep)
        assert svc.restart in ("on-failure", "unless-stopped", "no"), name
    assert graph["router"].depends_on == ()


def test_the_match_profile_carries_the_start_barrier_the_lease_and_the_pacing() -> None:
    graph = load_graph(COMPOSE, env={})
    match = {n for n, s in graph.items() if "match" in s.profiles}
    assert {"sim-match", "perception-blue", "strategy-blue", "referee"} <= match
    sim = graph["sim-match"].environment
    assert sim["PICKBUS_NAME"] == "sim" and sim["PICKBUS_PACE"] == "perception"
    assert sim["PICKBUS_LEASE"] == "strategy-{arm}"
    barrier = {w.format(arm="blue") for w in sim["PICKBUS_WAIT_FOR"].split(",")}
    players = {n for n in match | {n for n, s in graph.items() if not s.profiles} if n not in ("router", "sim-match")}
    assert barrier == players, (barrier, players)
    assert graph["referee"].environment["PICKBUS_EXIT_ON_FINAL"] == "1"   # ends `up --exit-code-from referee`
    assert graph["sim"].environment["PICKBUS_PACE"] == "none" and "PICKBUS_WAIT_FOR" not in graph["sim"].environment


def test_the_recorder_writes_a_new_file_per_start_into_the_runs_folder() -> None:
    rec = _services()["recorder"]
    assert rec["volumes"][0] == "${PICKBUS_RUNS:-./runs}:/runs"   # (and the secure profile's secrets, read-only)
    assert rec["environment"]["PICKBUS_RECORD_OUTPUT"] == "/runs/"   # a folder: a new <cell>-<time>.mcap per start
    assert "--output" not in rec["command"]   # one place says where: `pickbus match --record` replaces it
