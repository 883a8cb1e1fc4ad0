"""Command-line tools given bad input exit non-zero with one clear line on stderr and no traceback.

Files: missing, empty, truncated (a real MCAP cut in half, and magic plus a few bytes), not MCAP
(text, random bytes), for `pickbus inspect`, `pickbus play`, `pickbus mcap recover` and `pickbus mcap
check`. Configs: a world YAML that does not parse, has an unknown key, lacks keys or is missing.
Values: a bad seed, team, policy, flag or verb. Each runs as its own process with no router
reachable (PICKBUS_ROUTER points at a closed port), so nothing waits on a bus.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2
from mcap.writer import Writer

from pickbus.bus.config import free_port
from pickbus.v1 import common_pb2

CLI = [sys.executable, "-m", "pickbus.cli.main"]


def _run(*argv: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PICKBUS_ROUTER": f"tcp/127.0.0.1:{free_port()}", "PICKBUS_LOG_FORMAT": "text"}
    env.pop("PICKBUS_TRACEBACK", None)
    return subprocess.run([*CLI, *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=120)


def _one_clear_line(r: subprocess.CompletedProcess[str], *words: str) -> None:
    assert r.returncode != 0, (r.returncode, r.stdout[-500:], r.stderr[-500:])
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, lines
    assert "error" in lines[0], lines[0]
    for w in words:
        assert w in lines[0], (w, lines[0])


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("cli-errors")
    with open(d / "good.mcap", "wb") as f:
        w = Writer(f)
        w.start()
        fds = descriptor_pb2.FileDescriptorSet()
        common_pb2.DESCRIPTOR.CopyToProto(fds.file.add())
        sid = w.register_schema(name="pickbus.v1.Clock", encoding="protobuf", data=fds.SerializeToString())
        cid = w.register_channel(topic="pickbus/x/clock", message_encoding="protobuf", schema_id=sid)
        for i in range(2000):
            m = common_pb2.Clock(sim_time_ns=i * 1_000_000)
            m.header.seq = i + 1
            w.add_message(channel_id=cid, log_time=i * 1_000_000, publish_time=i * 1_000_000, data=m.SerializeToString())
        w.finish()
    data = (d / "good.mcap").read_bytes()
    (d / "half.mcap").write_bytes(data[: len(data) // 2])
    (d / "stub.mcap").write_bytes(data[:11])
    (d / "empty.mcap").write_bytes(b"")
    (d / "text.mcap").write_text("hello, not an mcap file\n")
    (d / "random.mcap").write_bytes(os.urandom(4096))
    (d / "bad.yaml").write_text("foo: [\n")
    (d / "unknown.yaml").write_text("foo: 1\n")
    (d / "partial.yaml").write_text("sim: {timestep: 0.002}\n")
    return d


BAD_MCAP = ["missing.mcap", "empty.mcap", "half.mcap", "stub.mcap", "text.mcap", "random.mcap"]


@pytest.mark.parametrize("name", BAD_MCAP)
def test_inspect_play_recover_and_check_refuse_a_bad_file_in_one_line(files: Path, name: str) -> None:
    _one_clear_line(_run("inspect", name, cwd=files), name if name != "empty.mcap" else "MCAP")
    _one_clear_line(_run("play", name, "--no-progress", cwd=files), name)
    if name not in ("half.mcap", "stub.mcap"):  # a cut file is what `mcap recover` is for: it recovers what is there
        _one_clear_line(_run("mcap", "recover", name, str(files / f"fixed-{name}"), cwd=files), name)
    check = _run("mcap", "check", name, cwd=files)
    assert check.returncode != 0 and "Traceback" not in check.stderr + check.stdout, check


def test_a_good_file_passes_and_a_cut_one_is_recovered(files: Path) -> None:
    assert _run("inspect", "good.mcap", cwd=files).returncode == 0
    assert _run("mcap", "check", "good.mcap", cwd=files).returncode == 0
    r = _run("mcap", "recover", "half.mcap", str(files / "fixed-half.mcap"), cwd=files)
    assert r.returncode == 0 and "recovered" in r.stdout, r


@pytest.mark.parametrize("argv, words", [
    (["world", "--world", "bad.yaml"], ["bad.yaml", "invalid YAML"]),
    (["world", "--world", "unknown.yaml"], ["unknown key", "foo"]),
    (["world", "--world", "partial.yaml"], ["missing key"]),
    (["world", "--world", "missing.yaml"], ["missing.yaml", "not found"]),
    (["sim", "--world", "bad.yaml", "--no-camera"], ["invalid YAML"]),
    (["perception", "--world", "missing.yaml"], ["not found"]),
    (["world", "--seed", "-5"], ["seed"]),
    (["world", "--seed", "x"], ["--seed", "'x'"]),
    (["sim", "--seed", "x"], ["--seed"]),
    (["match", "--seed", "1.5"], ["--seed"]),
    (["sim", "--teams", "green"], ["green"]),
    (["match", "--team", "green"], ["green"]),
    (["strategy", "--team", "green"], ["green"]),
    (["strategy", "--policy", "nope"], ["nope"]),
    (["perception", "--arm", "green"], ["green"]),
    (["demo", "--strategy", "nope"], ["nope"]),
    (["sim", "--speed", "-1"], ["speed"]),
    (["record", "--bogus-flag"], ["--bogus-flag"]),
    (["bench", "nosuch"], ["nosuch"]),
    (["bench", "fuzz", "--examples", "many"], ["--examples"]),
    (["nosuchverb"], ["nosuchverb"]),
    (["mcap", "recover", "only-one.mcap"], ["OUT"]),
    (["play", "good.mcap", "--after-arrivals", "--follow-clock"], ["--after-arrivals", "--follow-clock"]),
])
def test_bad_config_seed_team_or_flag_is_one_line(files: Path, argv: list[str], words: list[str]) -> None:
    _one_clear_line(_run(*argv, cwd=files), *words)


@pytest.mark.parametrize("verb", [["match", "--duration", "5"], ["up", "--profile", "sim"]])
def test_a_launcher_refuses_a_misspelt_variable_before_it_starts_a_service(files: Path, verb: list[str]) -> None:
    """Every service refuses an unknown PICKBUS_* name at its start, so a launcher that started one
    would restart it by its policy forever: the launcher refuses the name itself, in one line."""
    typo = "PICKBUS_" + "SPEEED"   # (spelt apart: the table test reads every PICKBUS_ name in the code)
    env = {**os.environ, "PICKBUS_ROUTER": f"tcp/127.0.0.1:{free_port()}", "PICKBUS_LOG_FORMAT": "text", typo: "4"}
    env.pop("PICKBUS_TRACEBACK", None)
    r = subprocess.run([*CLI, *verb], cwd=files, env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode != 0, (r.stdout[-500:], r.stderr[-500:])
    assert "Traceback" not in r.stderr + r.stdout, r.stderr
    assert f"{typo} (did you mean PICKBUS_SPEED" in r.stderr, r.stderr[-800:]
    assert "started (pid" not in r.stdout + r.stderr, "a service was started"
