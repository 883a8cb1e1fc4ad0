"""compose.yaml, the one description of the deployment: valid for Debian's docker-compose 1.29
under every profile (and with the eclipse/zenoh router override), a broken copy refused, and the
wiring the containers rely on (host network on loopback, healthchecks through `pickbus health`,
the match's start barrier, lease and pacing) present in the file itself.

`docker-compose config` needs no daemon. Skipped, with the reason, where docker-compose is not
installed (`make test` installs it, so CI never skips).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path
from typing import Any

import pytest
import yaml

from pickbus.launch import load_graph

ROOT = Path(__file__).resolve().parent.parent
COMPOSE = ROOT / "compose.yaml"
PROFILES = ("sim", "real", "match", "red", "record", "view")
COMPOSE_BIN = shutil.which("docker-compose")
needs_compose = pytest.mark.skipif(COMPOSE_BIN is None, reason="docker-compose is not installed "
                                   "(apt-get install docker-compose; `make test` does)")


def _config(folder: Path, *args: str) -> subprocess.CompletedProcess[str]:
    assert COMPOSE_BIN is not None
    return subprocess.run([COMPOSE_BIN, *args, "config", "-q"], cwd=folder, capture_output=True, text=True,
                          timeout=60)


def _copy(tmp: Path, text: str) -> Path:
    """The project folder with ``text`` as its compose.yaml (and the real .env beside it)."""
    (tmp / "compose.yaml").write_text(text)
    shutil.copy(ROOT / ".env", tmp / ".env")
    return tmp


@needs_compose
@pytest.mark.parametrize("profile", [None, *PROFILES])
def test_every_profile_is_valid(profile: str | None) -> None:
    r = _config(ROOT, "-f", "compose.yaml", *(["--profile", profile] if profile else []))
    assert r.returncode == 0, r.stderr


@needs_compose
def test_the_zenoh_router_override_is_valid() -> None:
    r = _config(ROOT, "-f", "compose.yaml", "-f", "compose.zenoh-router.yaml", "--profile", "match")
    assert r.returncode == 0, r.stderr


BROKEN = {
    "top-level name (1.29 refuses it)": lambda s: "name: pickbus\n" + s,
    "misspelt condition": lambda s: s.replace("condition: service_healthy", "condition: service_heathy"),
    "undefined dependency": lambda s: s.replace("    router:\n      condition:", "    routr:\n      condition:", 1),
    "unknown service key": lambda s: s.replace("  network_mode: host\n", "  network_mode: host\n  netwrk_mode: host\n", 1),
}


@needs_compose
def test_an_unchanged_copy_is_valid(tmp_path: Path) -> None:
    """The copies below fail for their change alone, not for being copied."""
    r = _config(_copy(tmp_path, COMPOSE.read_text()), "-f", "compose.yaml")
    assert r.returncode == 0, r.stderr


@needs_compose
@pytest.mark.parametrize("how", list(BROKEN))
def test_a_broken_copy_is_refused(how: str, tmp_path: Path) -> None:
    text = COMPOSE.read_text()
    broken = BROKEN[how](text)
    assert broken != text
    r = _config(_copy(tmp_path, broken), "-f", "compose.yaml")
    assert r.returncode != 0, f"{how}: accepted"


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


@needs_compose
def test_docker_compose_mounts_the_runs_folder_of_the_project_or_of_pickbus_runs(tmp_path: Path) -> None:
    """docker-compose 1.29 resolves ``${PICKBUS_RUNS:-./runs}`` against the project folder; an
    absolute PICKBUS_RUNS is taken as it is (tests/test_up_paths.py: the launcher's meaning)."""
    for runs, want in ((None, f"{ROOT}/runs:/runs:rw"), (str(tmp_path), f"{tmp_path}:/runs:rw")):
        env = {k: v for k, v in os.environ.items() if k != "PICKBUS_RUNS"}
        if runs:
            env["PICKBUS_RUNS"] = runs
        assert COMPOSE_BIN is not None
        r = subprocess.run([COMPOSE_BIN, "-f", "compose.yaml", "--profile", "record", "config"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert want in yaml.safe_load(r.stdout)["services"]["recorder"]["volumes"], r.stdout
