"""Typed settings (pickbus.settings): flag > variable > default, checked where they come from, read once."""

from __future__ import annotations

import argparse
import ast
import dataclasses
from pathlib import Path

import pytest

from pickbus.cli.main import VERBS, verb_parser
from pickbus.errors import ConfigError
from pickbus.settings import ServiceSettings, Settings, setting

REPO = Path(__file__).resolve().parents[2]

#: the verbs that run a service (a process with a liveliness token): each reads typed settings
SERVICE_VERBS = ("router", "sim", "gateway", "kinematics", "gripper", "perception", "camera", "strategy", "referee",
                 "record", "play", "view", "match-start")


@dataclasses.dataclass(frozen=True)
class _Demo(ServiceSettings):
    rate: float = setting(10.0, "a rate, Hz", env="PICKBUS_VIEW_IMAGE_HZ", low=0.0)
    quality: int = setting(80, "a quality", env="PICKBUS_JPEG_QUALITY", low=1, high=100)
    mode: str = setting("auto", "a mode", env="PICKBUS_CAMERA_DEMAND", choices=("auto", "on", "off"))
    teams: tuple[str, ...] = setting(("blue",), "arms", env="PICKBUS_TEAMS", choices=("red", "blue"))
    loud: bool = setting(False, "a switch", env="PICKBUS_MID_CAMERA")
    camera: bool = setting(True, "no camera", flag="--no-camera")


def _parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    _Demo.add_arguments(p)
    return p.parse_args(argv)


def test_a_flag_beats_its_variable_which_beats_the_default() -> None:
    env = {"PICKBUS_VIEW_IMAGE_HZ": "5", "PICKBUS_JPEG_QUALITY": "60"}
    s = _Demo.from_args(_parse(["--quality", "90", "--no-camera"]), env)
    assert (s.rate, s.quality, s.mode, s.camera, s.loud) == (5.0, 90, "auto", False, False)
    src = s.sources()
    assert src["rate"] == "env PICKBUS_VIEW_IMAGE_HZ" and src["quality"] == "flag" and src["mode"] == "default"
    assert src["camera"] == "flag"
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.rate = 1.0  # type: ignore[misc]


def test_an_empty_variable_is_unset_and_lists_and_switches_parse_from_text() -> None:
    s = _Demo.from_args(None, {"PICKBUS_VIEW_IMAGE_HZ": "", "PICKBUS_TEAMS": "red, blue", "PICKBUS_MID_CAMERA": "yes"})
    assert s.rate == 10.0 and s.teams == ("red", "blue") and s.loud is True
    assert _Demo.from_args(_parse(["--teams", "red"]), {}).teams == ("red",)


@pytest.mark.parametrize("env, words", [
    ({"PICKBUS_JPEG_QUALITY": "500"}, ["PICKBUS_JPEG_QUALITY=500", "out of range 1..100"]),
    ({"PICKBUS_JPEG_QUALITY": "high"}, ["PICKBUS_JPEG_QUALITY='high'", "invalid literal"]),
    ({"PICKBUS_VIEW_IMAGE_HZ": "nan"}, ["PICKBUS_VIEW_IMAGE_HZ=nan", "not a finite number"]),
    ({"PICKBUS_VIEW_IMAGE_HZ": "-1"}, ["PICKBUS_VIEW_IMAGE_HZ=-1.0", "out of range"]),
    ({"PICKBUS_CAMERA_DEMAND": "sometimes"}, ["PICKBUS_CAMERA_DEMAND='sometimes'", "auto, on, off"]),
    ({"PICKBUS_TEAMS": "red,green"}, ["green not one of red, blue"]),
    ({"PICKBUS_TEAMS": ","}, ["PICKBUS_TEAMS: empty"]),
    ({"PICKBUS_MID_CAMERA": "perhaps"}, ["PICKBUS_MID_CAMERA='perhaps'", "yes/no"]),
    ({"PICKBUS_" + "MID_CAMRA": "1"}, ["did you mean PICKBUS_MID_CAMERA"]),   # a typo: refused, not ignored
])
def test_a_bad_variable_is_refused_naming_it_and_what_is_valid(env: dict[str, str], words: list[str]) -> None:
    with pytest.raises(ConfigError) as exc:
        _Demo.from_args(None, env)
    for w in words:
        assert w in str(exc.value)


def test_a_bad_flag_value_is_refused_naming_the_flag() -> None:
    with pytest.raises(ConfigError, match="--rate=nan: not a finite number"):
        _Demo.from_args(_parse(["--rate", "nan"]), {})
    with pytest.raises(ConfigError, match="--quality=0: out of range 1..100"):
        _Demo.from_args(_parse(["--quality", "0"]), {})
    with pytest.raises(SystemExit):          # a flag's choices are argparse's usage error
        _parse(["--mode", "sometimes"])


def test_a_launchers_variables_are_settings_but_not_flags() -> None:
    s = _Demo.from_args(None, {"PICKBUS_RESTARTS": "3", "PICKBUS_LAST_EXIT": "exit 1", "PICKBUS_NEEDS": "-"})
    assert (s.restarts, s.last_exit, s.needs_or(["sim"])) == (3, "exit 1", ())
    assert _Demo.from_args(None, {}).needs_or(["sim"]) == ("sim",)
    with pytest.raises(SystemExit):
        _parse(["--restarts", "3"])
    names = [r["name"] for r in s.rows()]
    assert "PICKBUS_RESTARTS" in names and "PICKBUS_LAUNCHER_PID" not in names   # shown only when set


def test_a_setting_must_name_a_listed_variable() -> None:
    with pytest.raises(ConfigError, match="does not list"):
        setting(1, "x", env="PICKBUS_" + "NOT_A_VARIABLE")


@pytest.mark.parametrize("verb", SERVICE_VERBS)
def test_every_service_reads_typed_settings_whose_help_names_the_variables(verb: str) -> None:
    mod, parser = verb_parser(verb)
    typed = getattr(mod, "SETTINGS", None)
    assert isinstance(typed, type) and issubclass(typed, Settings) and dataclasses.is_dataclass(typed), verb
    assert dataclasses.fields(typed) and all(f.metadata.get("help") for f in dataclasses.fields(typed))
    text = parser.format_help()
    for f in dataclasses.fields(typed):
        env, cli = f.metadata.get("env"), f.metadata.get("cli", True)
        if env and cli and f.name not in typed.OMIT:
            assert env in text.replace("\n", " ").replace("  ", " "), (verb, f.name)
    defaults = typed.from_args(parser.parse_args(["x.mcap"] if verb == "play" else []), {})
    assert all(r["source"] == "default" for r in defaults.rows() if r["name"] != "file"), verb


def test_no_service_module_reads_the_environment_itself() -> None:
    """A service's settings come from its dataclass, read once: its modules do not call os.environ/getenv."""
    offenders = []
    for verb in SERVICE_VERBS:
        module = VERBS[verb][0]
        folder = REPO / Path(*module.split(".")[:-1])
        files = [folder / f"{module.split('.')[-1]}.py"] if folder.name in ("cli",) else sorted(folder.glob("*.py"))
        for path in files:
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.Attribute) and node.attr in ("environ", "getenv") and \
                        isinstance(node.value, ast.Name) and node.value.id == "os":
                    line = path.read_text().splitlines()[node.lineno - 1]
                    if "setdefault(\"MUJOCO_GL\"" in line or "setdefault(\"PYOPENGL" in line or "MUJOCO_GL" in line:
                        continue  # the renderer's own switch, not a pickbus setting
                    offenders.append(f"{path.relative_to(REPO)}:{node.lineno}")
    assert not offenders, f"read the environment outside their settings: {offenders}"
