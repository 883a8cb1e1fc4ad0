"""The one way to take a ``pickbus`` command's JSON result (:mod:`pickbus.testing.match_runner`):
the last ``{`` line that is a JSON object, and an error that names the command, its exit code and
its stderr when there is none (no process is started here: the runs are built by hand)."""

from __future__ import annotations

import pytest

from pickbus.errors import PickbusError
from pickbus.testing.match_runner import CLI, CliRun, MatchRunner, NoJsonResult, last_json


def _run(stdout: str, rc: int | None = 0, stderr: str = "", timed_out: bool = False) -> CliRun:
    return CliRun(["match", "--seed", "1"], rc, stdout, stderr, timed_out, 1.0)


def test_the_result_is_the_last_json_object_line() -> None:
    out = 'progress\n{"score": 1}\nmore text\n{"score": 2, "seed": 1}\n'
    assert last_json(out) == {"score": 2, "seed": 1}
    assert _run(out).json() == {"score": 2, "seed": 1}


def test_a_broken_or_non_object_last_line_falls_back_to_the_one_before() -> None:
    assert last_json('{"ok": true}\n{"cut off": \n') == {"ok": True}
    assert last_json('{"ok": true}\n[1, 2]\n') == {"ok": True}
    assert last_json("no json here\n") is None
    assert last_json("") is None


def test_no_result_names_the_command_its_exit_code_and_stderr() -> None:
    run = _run("starting\n", rc=3, stderr="x" * 5000 + "\nConfigError: no world file")
    assert run.result is None
    with pytest.raises(NoJsonResult) as err:
        run.json()
    text = str(err.value)
    assert "`match --seed 1`" in text and "exit code 3" in text and "ConfigError: no world file" in text
    assert len(text) < 5000, "only the tail of stderr"
    assert isinstance(err.value, PickbusError) and err.value.run is run


def test_a_timeout_says_so() -> None:
    with pytest.raises(NoJsonResult, match="timed out"):
        _run("", rc=None, timed_out=True).json()


def test_the_runner_runs_the_cli_of_this_interpreter() -> None:
    import sys

    assert CLI == [sys.executable, "-m", "pickbus.cli.main"]
    r = MatchRunner(env={"A": "1"}, timeout_s=5.0)
    assert (r.env, r.timeout_s, r.cwd) == ({"A": "1"}, 5.0, None)
