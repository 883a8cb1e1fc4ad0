"""Declared wiring (pickbus/launch/wiring.py, ``pickbus graph``): every deployment of the shipped
compose.yaml feeds each input its services need, a deployment without a producer fails naming the
service, the input row and the profile, and each declaration agrees with the ACL of its identity.
Pure: compose files and declarations only, no bus."""

from __future__ import annotations

import importlib
import os
from pathlib import Path
import pytest
import yaml

from pickbus.bus import keys
from pickbus.bus.keys import KeySpec
from pickbus.bus.wiring import Wiring
from pickbus.cli import graph as graph_cli
from pickbus.cli.main import VERBS, main
from pickbus.launch.wiring import REGISTRY, Deployment, Instance, Wired, deployments, wire
from pickbus.security.acl import ACCESS, acl

REPO = Path(__file__).resolve().parents[2]
COMPOSE = REPO / "compose.yaml"
CELL = "c"


def _wired(path: Path = COMPOSE) -> list[Wired]:
    return [wire(path, d, {}) for d in deployments(path)]


def test_every_deployment_of_the_shipped_compose_is_fed() -> None:
    for w in _wired():
        assert not w.missing, "\n".join(map(str, w.missing))
    match = next(w for w in _wired() if w.deployment.profiles == ("match",))
    pairs = {(lk.producer, lk.consumer, lk.row.name) for lk in match.links if not lk.optional}
    assert {("perception-blue", "strategy-blue", "detections"), ("sim-match", "referee", "sim_truth"),
            ("kinematics", "strategy-blue", "plan"), ("gripper", "strategy-blue", "gripper_action")} <= pairs


def test_every_profile_is_in_a_deployment() -> None:
    doc = yaml.safe_load(COMPOSE.read_text())
    profiles = {p for s in doc["services"].values() for p in s.get("profiles") or ()}
    listed = {p for d in deployments(COMPOSE) for p in d.profiles}
    one_shots = {p for d in deployments(COMPOSE) for s in d.only for p in doc["services"][s].get("profiles") or ()}
    assert profiles == listed | one_shots, "a compose profile no x-pickbus-deployments entry checks"


def _without(tmp_path: Path, *services: str) -> Path:
    """A copy of the shipped compose.yaml without ``services``."""
    doc = yaml.safe_load(COMPOSE.read_text())
    for s in services:
        del doc["services"][s]
    path = tmp_path / "compose.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_a_profile_without_a_producer_fails(tmp_path: Path) -> None:
    path = _without(tmp_path, "perception-blue")
    match = wire(path, Deployment(("match",)), {})
    lines = [str(m) for m in match.missing]
    assert {(m.service, m.row.name, m.arm) for m in match.missing} == {
        ("strategy-blue", "detections", "blue"), ("strategy-blue", "turntable", "blue"),
        ("strategy-blue", "predict", "blue")}
    assert any(line.startswith("profile match: strategy-blue needs detections (pickbus/<cell>/perception/blue/"
                               "detections)") for line in lines), lines
    assert "nobody" in graph_cli.mermaid(match) and "nobody" not in graph_cli.mermaid(_wired()[0])


def test_the_check_verb_exits_1_naming_service_input_and_profile(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    for var in [v for v in os.environ if v.startswith("PICKBUS_")]:
        monkeypatch.delenv(var)
    assert main(["graph", "--check", "--file", str(COMPOSE)]) == 0
    path = _without(tmp_path, "perception-blue")
    assert main(["graph", "--check", "--file", str(path), "--profile", "match"]) == 1
    err = capsys.readouterr().err
    assert "profile match: strategy-blue needs detections" in err
    # the red team alone has no sim: every robot row of red is missing; with match and its variables, none
    assert main(["graph", "--check", "--file", str(COMPOSE), "--profile", "red"]) == 1
    assert "profile red: strategy-red needs joint_state (pickbus/<cell>/robot/red/joint_state)" in capsys.readouterr().err
    assert main(["graph", "--check", "--file", str(COMPOSE), "--profile", "red,match", "--mermaid"]) == 0
    assert "strategy_red" in capsys.readouterr().out


def test_an_arm_bound_input_needs_a_producer_of_that_arm() -> None:
    """The red team with the sim of the blue arm only (PICKBUS_TEAMS not set to red,blue)."""
    w = wire(COMPOSE, Deployment(("match", "red")), {})
    assert ("strategy-red", "joint_state", "red") in {(m.service, m.row.name, m.arm) for m in w.missing}
    assert not [m for m in w.missing if m.service.endswith("-blue")]


def test_each_declaration_sits_beside_its_entry_point() -> None:
    """REGISTRY names verbs of the CLI; each declaration is the WIRING of the verb's package's
    ``wiring`` module, or of the verb's module itself."""
    for verb, wiring in REGISTRY.items():
        module = VERBS[verb][0]
        try:
            beside = importlib.import_module(module.rpartition(".")[0] + ".wiring")
        except ModuleNotFoundError:
            beside = importlib.import_module(module)
        assert beside.WIRING is wiring, verb


def test_wiring_refuses_a_row_twice_and_tokens() -> None:
    with pytest.raises(ValueError, match="both required and optional"):
        Wiring(inputs=(keys.CLOCK,), optional=(keys.CLOCK,))
    with pytest.raises(ValueError, match="twice"):
        Wiring(outputs=(keys.SCORE, keys.SCORE))
    with pytest.raises(ValueError, match="liveliness"):
        Wiring(outputs=(keys.ALIVE,))


def _exprs(row: KeySpec, inst: Instance) -> set[str]:
    """The concrete expressions of a declared row of ``inst`` (its arms, or every arm)."""
    arms: tuple[str | None, ...] = (*inst.arms, "*") if "{arm}" in row.template else (None,)
    return {row.expr(CELL, arm=a, service="*" if "{service}" in row.template else None,
                     topic="**" if "{topic}" in row.template else None) for a in arms}


def _rules(identity: str) -> dict[str, set[str]]:
    """rule name (pub, sub, query, serve) -> the key expressions the ACL allows ``identity``."""
    return {r["id"].split(":", 1)[1]: set(r["key_exprs"]) for r in acl(CELL, [identity])["rules"]}


def test_the_declarations_agree_with_the_acl() -> None:
    """Every declared output is allowed (published or answered) for the service's identity, every
    declared input readable (subscribed to, asked, or the whole cell)."""
    seen = set()
    for w in _wired():
        for inst in w.instances:
            if inst.wiring == Wiring():
                continue   # no key read or written (the router, certs)
            assert inst.identity in ACCESS, f"{inst.service}: identity {inst.identity!r} has no ACL entry"
            rules = _rules(inst.identity)
            for row in inst.wiring.outputs:
                allowed = rules.get("serve" if row.kind == "query" else "pub", set())
                assert _exprs(row, inst) & allowed, f"{inst.identity} may not output {row.name}"
            readable = rules.get("sub", set()) | rules.get("query", set())
            assert not inst.wiring.reads_all or keys.cell_keys(CELL) in readable, inst.identity
            for row in inst.wiring.reads:
                allowed = rules.get("query", set()) if row.kind == "query" else readable
                assert _exprs(row, inst) & allowed, f"{inst.identity} may not read {row.name}"
            seen.add(inst.verb)
    assert seen == set(REGISTRY) - {"router", "certs"}, "a declared verb no deployment starts"
