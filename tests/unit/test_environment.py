"""The table of ``PICKBUS_*`` variables (``pickbus.environment``) against the code, the typo check
every service runs at its start, and ``pickbus config``'s sources (flag, environment, default)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from pickbus import environment
from pickbus.cli import config as config_cli
from pickbus.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
NAME = re.compile(r"PICKBUS_[A-Z0-9_]*[A-Z0-9](?![A-Z0-9_])")   # a name, not a prefix (PICKBUS_RECORD_*)


def _names_in(paths: list[Path]) -> dict[str, str]:
    """name -> the first file naming it."""
    out: dict[str, str] = {}
    for p in paths:
        for n in NAME.findall(p.read_text(errors="replace")):
            out.setdefault(n, str(p.relative_to(ROOT)))
    return out


def _sources() -> list[Path]:
    code = [p for d in ("pickbus", "services", "bridge", "tests") for p in (ROOT / d).rglob("*.py")
            if "v1" not in p.parts and p.name not in ("test_environment.py", "environment.py")]
    deploy = [ROOT / f for f in ("compose.yaml", "compose.two-host.yaml", ".env", "Makefile") if (ROOT / f).exists()]
    deploy += [p for d in (".ci", "docker") for p in (ROOT / d).rglob("*") if p.is_file()]
    return code + deploy


def test_every_variable_the_code_or_the_deployment_names_is_in_the_table() -> None:
    named = _names_in(_sources())
    missing = {n: f for n, f in named.items() if n not in environment.VARIABLES}
    assert not missing, f"PICKBUS_* names missing from pickbus.environment.VARIABLES: {missing}"
    stale = sorted(set(environment.VARIABLES) - set(named))
    assert not stale, f"listed in pickbus.environment.VARIABLES but read nowhere: {stale}"


def test_a_misspelt_variable_is_refused_with_the_valid_name() -> None:
    typo = "PICKBUS_" + "POLCY"
    environment.check({"PICKBUS_POLICY": "static", "HOME": "/root"})   # known names and others pass
    with pytest.raises(ConfigError) as exc:
        environment.check({typo: "static", "PICKBUS_SEED": "1"})
    assert typo in str(exc.value) and "did you mean PICKBUS_POLICY" in str(exc.value)
    assert environment.unknown({typo: "x", "PICKBUS_SEED": "1"}) == [typo]


def test_config_says_where_each_setting_came_from() -> None:
    env = {"PICKBUS_POLICY": "periodic", "PICKBUS_DURATION": "90"}
    rows = {r["name"]: r for r in config_cli.settings("strategy", ["--team", "red", "--duration", "60"], env)}
    assert rows["--team"]["value"] == "red" and rows["--team"]["source"] == "flag"
    assert rows["--policy"]["value"] == "periodic" and rows["--policy"]["source"] == "env PICKBUS_POLICY"
    assert rows["--duration"]["value"] == 60.0 and rows["--duration"]["source"] == "flag"   # a flag beats its variable
    assert rows["--start-timeout"]["source"] == "default"
