"""One way to run a ``pickbus`` command as a child process and take its JSON result.

Every ``pickbus`` command that reports (``match``, ``play``, ``swap``, ``bench ... --json``) prints
one JSON object as the last ``{`` line of stdout. :class:`MatchRunner` runs such a command
(``python -m pickbus.cli.main ARGS``) with an environment, a timeout and captured output, and
returns that object; when there is none it raises :class:`NoJsonResult`, which names the command,
its exit code and the tail of its stderr. :meth:`MatchRunner.match` is ``pickbus match ARGS
--json`` with a wall timeout the match itself honours. :class:`MatchProcess` is a match started
in the background (its own process group) that a test or bench injects faults into while it runs;
its :meth:`~MatchProcess.result` parses the same last line (:func:`last_json`).

Tests and benches both use it::

    r = MatchRunner(env=plain_env()).match(["--seed", "1", "--strategy", "static"])
    ans = MatchRunner().json(["swap", "strategy-blue", "--set", "policy=predictive"])
"""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple, Sequence

from pickbus.errors import PickbusError
from pickbus.launch.control import launchers, request

__all__ = ["CLI", "MATCH_TIMEOUT_S", "NoJsonResult", "CliRun", "MatchRunner", "MatchProcess", "last_json", "MatchRun",
           "run_match", "CourseRun", "run_course"]

#: the command line of the ``pickbus`` CLI in this interpreter (no console script needed)
CLI = [sys.executable, "-m", "pickbus.cli.main"]
MATCH_TIMEOUT_S = 1600.0  #: wall s a test's match may take (a loaded machine runs far slower than real time)
_TAIL = 3000  #: characters of stdout / stderr an error and a result keep


def last_json(stdout: str) -> dict[str, Any] | None:
    """The last line of ``stdout`` that is a JSON object (lines starting with ``{``), or None."""
    for line in reversed(stdout.splitlines()):
        if not line.startswith("{"):
            continue
        try:
            obj = json.loads(line)
        except ValueError:
            continue
        if isinstance(obj, dict):
            return obj
    return None


class NoJsonResult(PickbusError):
    """A ``pickbus`` command printed no JSON result line (it failed, or timed out)."""

    def __init__(self, run: "CliRun") -> None:
        self.run = run
        how = "timed out" if run.timed_out else f"exit code {run.returncode}"
        super().__init__(f"no JSON result from `{' '.join(run.args)}` ({how}); "
                         f"stdout tail:\n{run.stdout[-_TAIL // 2:]}\nstderr tail:\n{run.stderr[-_TAIL:]}")


@dataclasses.dataclass(frozen=True)
class CliRun:
    """A finished ``pickbus`` command: its arguments (after ``pickbus``), exit code (None when it
    was killed at its timeout), output, and whether it timed out."""

    args: list[str]
    returncode: int | None
    stdout: str
    stderr: str
    timed_out: bool
    wall_s: float

    @property
    def result(self) -> dict[str, Any] | None:
        """The JSON result (the last ``{`` line of stdout), or None."""
        return last_json(self.stdout)

    def json(self) -> dict[str, Any]:
        """The JSON result; raises :class:`NoJsonResult` when there is none."""
        out = self.result
        if out is None:
            raise NoJsonResult(self)
        return out


def _text(b: str | bytes | None) -> str:
    return b.decode(errors="replace") if isinstance(b, bytes) else (b or "")


class MatchRunner:
    """Runs ``pickbus`` commands as child processes: ``env`` (default: this process's environment),
    ``timeout_s`` (wall s; per call overridable), ``cwd`` (default: this process's)."""

    def __init__(self, env: dict[str, str] | None = None, timeout_s: float = MATCH_TIMEOUT_S,
                 cwd: Path | None = None) -> None:
        self.env = env
        self.timeout_s = timeout_s
        self.cwd = cwd

    def run(self, args: Sequence[str], *, env: dict[str, str] | None = None,
            timeout_s: float | None = None) -> CliRun:
        """``pickbus ARGS``, to its end or its timeout (then killed: ``timed_out``, output so far)."""
        argv = [*CLI, *args]
        t0 = time.monotonic()
        try:
            p = subprocess.run(argv, env=env or self.env, capture_output=True, text=True, cwd=self.cwd,
                               timeout=timeout_s or self.timeout_s, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired as exc:
            return CliRun(list(args), None, _text(exc.stdout), _text(exc.stderr), True, time.monotonic() - t0)
        return CliRun(list(args), p.returncode, p.stdout, p.stderr, False, time.monotonic() - t0)

    def json(self, args: Sequence[str], *, env: dict[str, str] | None = None,
             timeout_s: float | None = None) -> dict[str, Any]:
        """``pickbus ARGS``'s JSON result; raises :class:`NoJsonResult` when it printed none."""
        return self.run(args, env=env, timeout_s=timeout_s).json()

    def match(self, args: Sequence[str], *, env: dict[str, str] | None = None, timeout_s: float | None = None,
              margin_s: float = 100.0) -> dict[str, Any]:
        """``pickbus match ARGS --json``; its JSON result with ``_rc`` (the exit code) and ``_stderr``
        (the tail of the match's log stream) added, for assertions.

        The match is told to give up ``margin_s`` before the timeout (``--wall-timeout``), so that a
        slow run ends with its own error and its services stopped instead of being killed. Raises
        :class:`NoJsonResult` when the match printed no JSON result."""
        limit = timeout_s or self.timeout_s
        run = self.run(["match", *args, "--json", "--wall-timeout", str(max(60.0, limit - margin_s))],
                       env=env, timeout_s=limit)
        out = run.json()
        out["_rc"] = run.returncode
        out["_stderr"] = run.stderr[-_TAIL:]
        return out


class MatchProcess:
    """``pickbus match --json`` started in the background as its own process group (faults can be
    injected into it while it runs); its folder ``workdir/name`` holds the logs, the recording
    (``rec/``, a new file per recorder start) and the match's stderr (``match.err``)."""

    def __init__(self, workdir: Path, name: str, seed: int, strategy: str, duration: float,
                 record: bool = True, env: dict[str, str] | None = None) -> None:
        self.dir = workdir / name
        self.dir.mkdir(parents=True, exist_ok=True)
        self.record_dir = self.dir / "rec"
        argv = [*CLI, "match", "--seed", str(seed), "--strategy", strategy, "--duration", str(duration),
                "--logs", str(self.dir / "logs"), "--json"]
        if record:
            argv += ["--record", str(self.record_dir) + "/"]
        self.err = open(self.dir / "match.err", "wb")
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=self.err, stdin=subprocess.DEVNULL,
                                     env={**os.environ, **(env or {})}, start_new_session=True)
        self.info: dict[str, Any] = {}

    def alive(self) -> bool:
        return self.proc.poll() is None

    def launcher(self, timeout_s: float = 300.0) -> dict[str, Any]:
        """The launcher's description (cell, endpoint, control socket), once its socket is up."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end and self.proc.poll() is None:
            found = [i for i in launchers() if int(i.get("pid", 0)) == self.proc.pid]
            if found:
                self.info = found[0]
                return self.info
            time.sleep(0.5)
        raise RuntimeError(f"no launcher for the match (exit {self.proc.poll()}); see {self.dir}")

    def pids(self) -> dict[str, int]:
        """Stack service name -> pid, from the launcher."""
        ans = request(str(self.info["socket"]), {"op": "list"}, timeout_s=10.0)
        return {str(k): int(v) for k, v in (ans.get("services") or {}).items()}

    def result(self, timeout_s: float) -> dict[str, Any]:
        """Wait for the match to end (killed after ``timeout_s``); its JSON result with ``rc`` (the
        exit code) added, ``{"error": "no JSON"}`` when it printed none."""
        try:
            out, _ = self.proc.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.kill()
            out, _ = self.proc.communicate()
        finally:
            self.err.close()
        res = last_json(out.decode(errors="replace")) or {"error": "no JSON"}
        res["rc"] = self.proc.returncode
        return res

    def kill(self) -> None:
        """SIGTERM the process group, SIGKILL it after 60 s."""
        try:
            os.killpg(self.proc.pid, signal.SIGTERM)
            self.proc.wait(timeout=60)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass


class MatchRun(NamedTuple):
    """A finished ``pickbus match``: the arguments it ran with (without ``--json``) and its JSON result."""

    args: list[str]
    result: dict[str, Any]


def run_match(args: list[str], env: dict[str, str] | None = None,
              timeout_s: float = MATCH_TIMEOUT_S) -> dict[str, Any]:
    """``MatchRunner(env, timeout_s).match(args)``: ``pickbus match ARGS --json``'s result."""
    return MatchRunner(env, timeout_s).match(args)


class CourseRun(NamedTuple):
    """A finished ``pickbus course run``: the command (its exit code and output) and the script's
    own log (``strategy-<team>.log`` of the run's logs folder; "" when there is none)."""

    proc: CliRun
    script_log: str


def run_course(script: Path, args: list[str], logs: Path, cwd: Path, team: str = "blue",
               timeout_s: float = 1200.0) -> CourseRun:
    """``pickbus course run SCRIPT --team TEAM ARGS --logs LOGS --json`` as a child process in ``cwd``."""
    run = MatchRunner(timeout_s=timeout_s, cwd=cwd).run(
        ["course", "run", str(script), "--team", team, *args, "--logs", str(logs), "--json"])
    log = logs / f"strategy-{team}.log"
    return CourseRun(run, log.read_text() if log.exists() else "")
