"""Which compose file the launcher reads, with no process: ``$PICKBUS_COMPOSE``, else
``./compose.yaml`` in the working directory, else the copy an installed wheel carries in
``pickbus/launch/`` (setup.py copies the checkout's in at build time), else a ConfigError naming
every place looked. Whichever file it is, its relative host paths (``./runs``, ``./config``,
``./secrets``) mean the working directory. The real check (a wheel in a fresh venv, `pickbus demo`
from an empty folder): docs/development.md, *Install from a wheel*.
"""

from __future__ import annotations

import ast
import shutil
from pathlib import Path

import pytest

from pickbus.errors import ConfigError, PickbusError
from pickbus.launch import find_compose, load_graph
from pickbus.launch.graph import COMPOSE_ENV, PACKAGED_DIR, compose_places

ROOT = Path(__file__).resolve().parents[2]


def _file(folder: Path, name: str = "compose.yaml") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text("services: {}\n")
    return path


def test_lookup_order_env_then_working_directory_then_package(tmp_path: Path) -> None:
    cwd, pkg, own = tmp_path / "cwd", tmp_path / "pkg", tmp_path / "own"
    cwd.mkdir()
    packaged = _file(pkg)
    src_dir = tmp_path / "src"
    assert find_compose(env={}, cwd=cwd, packaged=pkg, checkout=src_dir) == packaged    # nothing else: the package's
    here = _file(cwd)
    assert find_compose(env={}, cwd=cwd, packaged=pkg, checkout=src_dir) == here        # ./compose.yaml wins over it
    mine = _file(own, "mine.yaml")
    assert find_compose(env={COMPOSE_ENV: str(mine)}, cwd=cwd, packaged=pkg, checkout=src_dir) == mine  # the variable
    assert find_compose(env={COMPOSE_ENV: ""}, cwd=cwd, packaged=pkg, checkout=src_dir) == here  # empty: unset
    assert [w for w, _ in compose_places(env={COMPOSE_ENV: str(mine)}, cwd=cwd, packaged=pkg, checkout=src_dir)] == [
        f"${COMPOSE_ENV}", "the working directory", "the package's copy", "the source checkout"]
    src = _file(src_dir)   # last: an editable install run from another folder
    here.unlink()
    packaged.unlink()
    assert find_compose(env={}, cwd=cwd, packaged=pkg, checkout=src_dir) == src


def test_pickbus_compose_naming_no_file_is_an_error_not_a_fallback(tmp_path: Path) -> None:
    _file(tmp_path / "cwd")
    missing = tmp_path / "nope.yaml"
    with pytest.raises(ConfigError, match=f"{COMPOSE_ENV}.*{missing}"):
        find_compose(env={COMPOSE_ENV: str(missing)}, cwd=tmp_path / "cwd", packaged=tmp_path / "pkg",
                     checkout=tmp_path / "src")


def test_nowhere_is_one_config_error_listing_every_place(tmp_path: Path) -> None:
    cwd, pkg = tmp_path / "cwd", tmp_path / "pkg"
    with pytest.raises(ConfigError) as err:
        find_compose(env={}, cwd=cwd, packaged=pkg, checkout=tmp_path / "src")
    text = str(err.value)
    assert isinstance(err.value, PickbusError) and "\n" not in text
    assert str(cwd / "compose.yaml") in text and str(pkg / "compose.yaml") in text and COMPOSE_ENV in text
    # the two-host file: the same places, without the variable (it names compose.yaml only)
    with pytest.raises(ConfigError, match="compose.two-host.yaml not found") as err:
        find_compose("compose.two-host.yaml", env={COMPOSE_ENV: str(_file(tmp_path / "x"))}, cwd=cwd, packaged=pkg,
                     checkout=tmp_path / "src")
    assert str(pkg / "compose.two-host.yaml") in str(err.value)


def test_the_packaged_copy_is_this_package_folder_and_the_source_tree_holds_none() -> None:
    # one source of truth: the top-level compose.yaml; the build copies it (setup.py's LAUNCH_DATA)
    assert PACKAGED_DIR == ROOT / "pickbus" / "launch"
    for name in ("compose.yaml", "compose.two-host.yaml", ".env"):
        assert (ROOT / name).is_file(), name
        assert not (PACKAGED_DIR / name).exists(), f"pickbus/launch/{name}: a second copy in the source tree"
    tree = ast.parse((ROOT / "setup.py").read_text())
    data = next(ast.literal_eval(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
                and any(isinstance(t, ast.Name) and t.id == "LAUNCH_DATA" for t in n.targets))
    assert data == ("compose.yaml", "compose.two-host.yaml", ".env")


def test_host_paths_of_the_packaged_copy_mean_the_working_directory(tmp_path: Path) -> None:
    pkg, work = tmp_path / "site-packages" / "pickbus" / "launch", tmp_path / "work"
    pkg.mkdir(parents=True)
    work.mkdir()
    shutil.copy(ROOT / "compose.yaml", pkg / "compose.yaml")
    path = find_compose(env={}, cwd=work, packaged=pkg, checkout=tmp_path / "src")
    assert path == pkg / "compose.yaml"
    graph = load_graph(path, env={"PICKBUS_SECRETS": "/run/pickbus-secrets"}, workdir=work)
    assert graph["recorder"].environment["PICKBUS_RECORD_OUTPUT"] == f"{work}/runs/"
    assert graph["camera-blue"].environment["PICKBUS_CAMERA_CALIBRATION"] == f"{work}/config/camera.yaml"
    assert graph["sim"].environment["PICKBUS_SECRETS"] == f"{work}/secrets"
    hosts = {m.host for s in graph.values() for m in s.mounts}
    assert hosts and all(h.is_relative_to(work) for h in hosts), hosts   # nothing beside the package's copy
