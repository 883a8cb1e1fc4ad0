"""`pickbus up`'s reading of compose.yaml, no process: the selection follows profiles, ``--only``
and ``--except``; restart policies; the env file feeds the compose variables. The cell of
compose.yaml as local processes: tests/system/test_up.py."""

from __future__ import annotations

from pathlib import Path

import pytest

from pickbus.errors import ConfigError
from pickbus.launch import RestartPolicy, load_graph, read_env_file, select

ROOT = Path(__file__).resolve().parents[2]


def test_selection_follows_profiles_only_and_except() -> None:
    graph = load_graph()
    assert select(graph, ["sim"]) == ["router", "sim", "kinematics", "gripper"]
    assert select(graph, []) == ["router", "kinematics", "gripper"]
    match = select(graph, ["match,record"])
    assert match[0] == "router" and {"sim-match", "perception-blue", "strategy-blue", "referee", "recorder"} <= set(match)
    assert "sim" not in match and "strategy-red" not in match
    assert select(graph, [], only=["gripper"]) == ["router", "gripper"]  # with what it depends on
    assert select(graph, ["sim"], exclude=["router"]) == ["sim", "kinematics", "gripper"]
    with pytest.raises(ConfigError, match="unknown service"):
        select(graph, [], only=["grippr"])


def test_restart_policies() -> None:
    assert not RestartPolicy.parse("no").wants(1, 0)
    assert RestartPolicy.parse("on-failure").wants(-9, 5) and not RestartPolicy.parse("on-failure").wants(0, 0)
    assert RestartPolicy.parse("always").wants(0, 100) and RestartPolicy.parse("unless-stopped").wants(0, 0)
    assert RestartPolicy.parse("on-failure:2").wants(1, 1) and not RestartPolicy.parse("on-failure:2").wants(1, 2)
    with pytest.raises(ConfigError, match="restart policy"):
        RestartPolicy.parse("sometimes")
    graph = load_graph()
    assert graph["kinematics"].restart == "on-failure" and graph["referee"].restart == "no"


def test_the_env_file_feeds_the_compose_variables(tmp_path: Path) -> None:
    assert read_env_file(ROOT / ".env")["COMPOSE_PROFILES"] == "sim"
    f = tmp_path / "cell.env"
    f.write_text("# a comment\nPICKBUS_CELL='lab'\nPICKBUS_TEAMS=red,blue\n")
    values = read_env_file(f)
    graph = load_graph(env=values)
    assert graph["gripper"].environment["PICKBUS_CELL"] == "lab"
    assert graph["gripper"].environment["PICKBUS_TEAMS"] == "red,blue"
    f.write_text("NOT A PAIR\n")
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        read_env_file(f)
