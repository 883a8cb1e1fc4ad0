"""compose.yaml, the one description of the deployment: valid for Debian's docker-compose 1.29
under every profile (and with the eclipse/zenoh router override), a broken copy refused, and the
recorder's runs folder as docker-compose mounts it. The wiring the containers rely on, read from
the file itself: tests/unit/test_compose.py.

`docker-compose config` needs no daemon. Skipped, with the reason, where docker-compose is not
installed (`make test` installs it, so CI never skips).
"""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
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


@needs_compose
def test_docker_compose_mounts_the_runs_folder_of_the_project_or_of_pickbus_runs(tmp_path: Path) -> None:
    """docker-compose 1.29 resolves ``${PICKBUS_RUNS:-./runs}`` against the project folder; an
    absolute PICKBUS_RUNS is taken as it is (tests/unit/test_up_paths.py: the launcher's meaning)."""
    for runs, want in ((None, f"{ROOT}/runs:/runs:rw"), (str(tmp_path), f"{tmp_path}:/runs:rw")):
        env = {k: v for k, v in os.environ.items() if k != "PICKBUS_RUNS"}
        if runs:
            env["PICKBUS_RUNS"] = runs
        assert COMPOSE_BIN is not None
        r = subprocess.run([COMPOSE_BIN, "-f", "compose.yaml", "--profile", "record", "config"], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        assert want in yaml.safe_load(r.stdout)["services"]["recorder"]["volumes"], r.stdout
