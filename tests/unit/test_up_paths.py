"""compose.yaml's container paths have a host meaning for the local launcher, read with no process.

The recorder's ``/runs/`` is the ``${PICKBUS_RUNS:-./runs}`` bind mount: under docker the project's
``./runs`` (tests/system/test_compose.py), under `pickbus up` ``./runs`` of its working directory
(or ``$PICKBUS_RUNS``); the secrets and config folders likewise. A real `pickbus up --only recorder`
recording there: tests/bus/test_up_paths.py.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Mapping

import pytest

from pickbus.errors import ConfigError
from pickbus.launch import ServiceDef, load_graph, select

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "compose.yaml"
TWO_HOST = ROOT / "compose.two-host.yaml"
TARGETS = ("/runs", "/run/pickbus-secrets", "/run/pickbus-config")


def _values(graph: Mapping[str, ServiceDef]) -> list[tuple[str, str]]:
    """(service, value) for every argument, environment value and healthcheck argument."""
    return [(n, v) for n, s in graph.items() for v in (*s.command, *s.environment.values(), *s.healthcheck)]


def test_container_paths_become_folders_of_the_working_directory(tmp_path: Path) -> None:
    env = {"PICKBUS_SECRETS": "/run/pickbus-secrets"}   # the secure profile, as for docker
    graph = load_graph(COMPOSE, env=env, workdir=tmp_path)
    assert graph["recorder"].environment["PICKBUS_RECORD_OUTPUT"] == f"{tmp_path}/runs/"   # the trailing / kept
    assert graph["camera-blue"].environment["PICKBUS_CAMERA_CALIBRATION"] == f"{tmp_path}/config/camera.yaml"
    assert graph["certs"].command[-2:] == ("--out", f"{tmp_path}/secrets")   # `pickbus certs`' default folder
    for name in ("router", "sim", "recorder", "strategy-blue"):
        assert graph[name].environment["PICKBUS_SECRETS"] == f"{tmp_path}/secrets", name
    left = [(n, v) for n, v in _values(graph) if v.startswith(TARGETS)]
    assert not left, f"container paths the launcher would use on the host: {left}"
    mounts = {m.target: m for m in graph["recorder"].mounts}
    assert mounts["/runs"].host == tmp_path / "runs" and not mounts["/runs"].read_only
    assert mounts["/run/pickbus-secrets"].volume == "secrets" and mounts["/run/pickbus-secrets"].read_only


def test_pickbus_runs_moves_the_recordings(tmp_path: Path) -> None:
    for runs, want in (("./rec/a", tmp_path / "rec" / "a"), (str(tmp_path / "abs"), tmp_path / "abs"),
                       ("~/pickbus-runs", Path.home() / "pickbus-runs")):
        graph = load_graph(COMPOSE, env={"PICKBUS_RUNS": runs}, workdir=tmp_path)
        assert graph["recorder"].environment["PICKBUS_RECORD_OUTPUT"] == f"{want}/", runs
    # a host path of one's own is passed as it is (it is below no mount target)
    graph = load_graph(COMPOSE, env={"PICKBUS_SECRETS": "/etc/pickbus/secrets"}, workdir=tmp_path)
    assert graph["sim"].environment["PICKBUS_SECRETS"] == "/etc/pickbus/secrets"
    # the two-host file gives its recorder the same meaning
    two = load_graph(TWO_HOST, env={"PICKBUS_HOST": "compute", "PICKBUS_PEER": "tcp/127.0.0.1:1"}, workdir=tmp_path)
    assert two["recorder"].environment["PICKBUS_RECORD_OUTPUT"] == f"{tmp_path}/runs/"


def test_a_volume_name_the_file_does_not_declare_is_refused_as_docker_does(tmp_path: Path) -> None:
    # PICKBUS_RUNS without ./ or / is a volume name for docker too ("no declaration was found")
    with pytest.raises(ConfigError, match="named volume 'runs' is not declared"):
        load_graph(COMPOSE, env={"PICKBUS_RUNS": "runs"}, workdir=tmp_path)


def test_match_record_replaces_the_recorders_folder_instead_of_adding_an_output(tmp_path: Path) -> None:
    from pickbus.cli import match

    parser = argparse.ArgumentParser()
    match.add_arguments(parser)
    for record, want in ((str(tmp_path / "m.mcap"), str(tmp_path / "m.mcap")), (f"{tmp_path}/d/", f"{tmp_path}/d/")):
        plan = match.environment(parser.parse_args(["--record", record]), ["blue"], {"blue": "static"}, "c")
        assert plan.env["recorder"]["PICKBUS_RECORD_OUTPUT"] == want   # wins over compose's /runs/
        assert "recorder" not in plan.extra   # no second --output on its command line


def test_the_record_profile_starts_the_recorder_behind_the_router() -> None:
    graph = load_graph(COMPOSE, env={})
    assert "recorder" in select(graph, ["record"]) and "recorder" not in select(graph, ["sim"])
    assert select(graph, [], only=["recorder"]) == ["router", "recorder"]
