"""`pickbus up`: the cell of compose.yaml as local processes, with a real router, sim and services.

The `sim` profile (router, sim, kinematics, gripper) starts in dependency order, every service in
its own process group; the sim SIGKILLed (restart: on-failure) comes back, `pickbus status`
counts the restart, and the gripper, which needs the robot, reports DEGRADED with the reason
while it is gone and RUNNING once it is back, without exiting; SIGINT (Ctrl-C) and SIGTERM to the
launcher leave no process behind, and the services of a SIGKILLed launcher stop themselves. A
player that crashes mid-match (`pickbus match`) is restarted and reported, not a reason to abort. The
selection, restart policies and env file on the real compose.yaml: tests/unit/test_up.py.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable, Iterator

import pytest

from pickbus.bus import keys
from pickbus.bus.config import BusConfig, free_port
from pickbus.bus.node import Node
from pickbus.launch.procs import group_members
from pickbus.testing.match_runner import MatchRunner, last_json
from pickbus.v1 import common_pb2

CLI = [sys.executable, "-m", "pickbus.cli.main"]
SIM_CELL = ("router", "sim", "kinematics", "gripper")


class Up:
    """A `pickbus up` process, its router endpoint and the environment clients need to reach it."""

    def __init__(self, cell: str, *args: str) -> None:
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.env = {**os.environ, "PICKBUS_CELL": cell, "PICKBUS_ROUTER": self.endpoint, "PICKBUS_SPEED": "1",
                    "PICKBUS_TEAMS": "blue"}
        self.bus = BusConfig(cell=cell, connect=(self.endpoint,))
        fd, path = tempfile.mkstemp(prefix=f"pickbus-up-{cell}-", suffix=".log")
        os.close(fd)
        self.log_path = Path(path)
        with open(path, "wb") as out:
            self.popen = subprocess.Popen([*CLI, "up", "--router", self.endpoint, "--no-color", *args],
                                          env=self.env, stdout=out, stderr=subprocess.STDOUT)

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def status(self) -> dict[str, dict[str, Any]]:
        r = MatchRunner(self.env, timeout_s=120.0).run(["status", "--json"])
        assert r.returncode == 0, r.stderr
        return {row["name"]: row for row in r.json()["services"]}

    def status_until(self, ready: Callable[[dict[str, dict[str, Any]]], bool],
                     wall_s: float = 240.0) -> dict[str, dict[str, Any]]:
        """`pickbus status --json` until ``ready(rows)`` holds or ``wall_s`` pass (the last rows)."""
        end = time.monotonic() + wall_s
        while True:
            rows = self.status()
            if ready(rows) or time.monotonic() > end or self.popen.poll() is not None:
                return rows
            time.sleep(1.0)

    def stop(self, sig: int = signal.SIGINT, wall_s: float = 90.0) -> int:
        if self.popen.poll() is None:
            self.popen.send_signal(sig)
            try:
                self.popen.wait(wall_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait()
        return int(self.popen.returncode)


def _running(names: tuple[str, ...]) -> Callable[[dict[str, dict[str, Any]]], bool]:
    return lambda rows: all(rows.get(n, {}).get("state") == "RUNNING" for n in names)


def _left_behind(pids: list[int]) -> dict[int, list[int]]:
    """Process group -> its live members, for the groups of ``pids`` (each service leads its own)."""
    return {p: m for p in pids if (m := group_members(p))}


@pytest.fixture(scope="module")
def sim_cell() -> Iterator[Up]:
    up = Up("uptest", "--profile", "sim")
    try:
        yield up
    finally:
        up.stop()


def test_up_starts_the_profile_in_its_own_process_groups(sim_cell: Up) -> None:
    rows = sim_cell.status_until(_running(SIM_CELL))
    assert _running(SIM_CELL)(rows), (rows, sim_cell.log()[-3000:])
    log = sim_cell.log()
    assert log.index("router is healthy") < log.index("sim started"), "services start after the router's health"
    for n in SIM_CELL:
        pid = rows[n]["pid"]
        assert os.getpgid(pid) == pid != sim_cell.popen.pid, f"{n} leads its own process group"
        assert rows[n]["restarts"] == 0
    # one stream: every service's lines under its prefix
    assert "kinematics      | " in log and "sim             | " in log and "launcher        | " in log


def test_a_killed_service_comes_back_counted_and_its_dependants_degrade(sim_cell: Up) -> None:
    rows = sim_cell.status_until(_running(SIM_CELL))
    assert _running(SIM_CELL)(rows), rows
    old_pid = rows["sim"]["pid"]
    grip_pid = rows["gripper"]["pid"]
    seen: list[tuple[float, common_pb2.ServiceStatus]] = []
    with Node("up-test", sim_cell.bus, clock=False) as node:
        node.subscribe(keys.SERVICE_STATUS, common_pb2.ServiceStatus, lambda m: seen.append((time.monotonic(), m)),
                       service="gripper")
        time.sleep(2.0)
        t_kill = time.monotonic()
        os.kill(old_pid, signal.SIGKILL)  # a crash, not a stop: restart: on-failure applies
        rows = sim_cell.status_until(lambda r: r.get("sim", {}).get("restarts") == 1
                                     and _running(SIM_CELL)(r) and r["sim"]["pid"] != old_pid)
    assert rows.get("sim", {}).get("restarts") == 1, (rows, sim_cell.log()[-3000:])
    assert _running(SIM_CELL)(rows), rows
    assert rows["sim"]["pid"] != old_pid and rows["sim"]["last_error"].startswith("killed by SIGKILL at "), rows["sim"]
    assert rows["gripper"]["pid"] == grip_pid, "the gripper kept running through the sim's restart"
    assert "sim exited (killed by SIGKILL); restart 1 in " in sim_cell.log()
    after = [(t, m) for t, m in seen if t > t_kill]
    degraded = [(t, m) for t, m in after if m.state == common_pb2.ServiceStatus.DEGRADED]
    assert degraded, [common_pb2.ServiceStatus.State.Name(m.state) for _, m in after]
    assert degraded[0][1].state_reason.startswith("needs sim|gateway (gone "), degraded[0][1].state_reason
    back = [m for t, m in after if t > degraded[0][0] and m.state == common_pb2.ServiceStatus.RUNNING]
    assert back and not back[-1].state_reason, "RUNNING again once the sim is back"
    print(f"gripper DEGRADED {degraded[0][0] - t_kill:.3f} s after the sim was killed")


def test_ctrl_c_leaves_no_process_behind(sim_cell: Up) -> None:
    rows = sim_cell.status_until(_running(SIM_CELL))
    pids = [rows[n]["pid"] for n in SIM_CELL if rows.get(n, {}).get("pid")]
    assert len(pids) == len(SIM_CELL), rows
    assert sim_cell.stop(signal.SIGINT) == 0, sim_cell.log()[-3000:]
    assert not _left_behind(pids), _left_behind(pids)
    log = sim_cell.log()
    assert "SIGINT: stopping every service" in log and log.rstrip().endswith("stopped"), log[-2000:]


def test_sigterm_to_the_launcher_leaves_no_process_behind() -> None:
    up = Up("uptest-term", "--only", "router,kinematics")
    try:
        rows = up.status_until(_running(("router", "kinematics")))
        assert _running(("router", "kinematics"))(rows), (rows, up.log()[-3000:])
        assert set(rows) >= {"router", "kinematics"} and "gripper" not in rows  # --only: just these
        pids = [rows["router"]["pid"], rows["kinematics"]["pid"]]
    finally:
        code = up.stop(signal.SIGTERM)
    assert code == 0, up.log()[-3000:]
    assert not _left_behind(pids), _left_behind(pids)


def test_services_of_a_killed_launcher_stop_themselves() -> None:
    """SIGKILL leaves the launcher no chance to clean up: its services notice they are orphaned."""
    up = Up("uptest-kill", "--only", "router,kinematics")
    try:
        rows = up.status_until(_running(("router", "kinematics")))
        assert _running(("router", "kinematics"))(rows), (rows, up.log()[-3000:])
        pids = [rows["router"]["pid"], rows["kinematics"]["pid"]]
    finally:
        up.stop(signal.SIGKILL)
    end = time.monotonic() + 60.0
    while _left_behind(pids) and time.monotonic() < end:
        time.sleep(0.2)
    assert not _left_behind(pids), _left_behind(pids)


def _child(parent: int, needle: str) -> int | None:
    """The pid of ``parent``'s child process whose command line contains ``needle``."""
    for d in Path("/proc").iterdir():
        try:
            stat = (d / "stat").read_text()
            if d.name.isdigit() and int(stat[stat.rfind(")") + 2:].split()[1]) == parent \
                    and needle in (d / "cmdline").read_bytes().replace(b"\0", b" ").decode():
                return int(d.name)
        except (OSError, ValueError, IndexError):
            continue
    return None


@pytest.mark.slow
def test_a_match_restarts_a_crashed_player_and_reports_it(tmp_path: Path) -> None:
    """perception-blue SIGKILLed mid-match: restarted by its policy, counted in the JSON, the match
    plays on to its final score."""
    p = subprocess.Popen([*CLI, "match", "--seed", "1", "--duration", "30", "--strategy", "static",
                          "--logs", str(tmp_path)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 300.0
        log = tmp_path / "perception-blue.log"
        while time.monotonic() < end and p.poll() is None and "perception running" not in (
                log.read_text(errors="replace") if log.exists() else ""):
            time.sleep(0.5)
        pid = _child(p.pid, "perception --arm blue")
        assert pid is not None, "no perception-blue process under the match"
        time.sleep(3.0)  # well into the match
        os.kill(pid, signal.SIGKILL)
        out, err = p.communicate(timeout=900)
    finally:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            p.wait(60)
    assert p.returncode == 0, err[-3000:]
    result = last_json(out)
    assert result is not None, out[-2000:]
    assert result["restarts"] == {"perception-blue": 1}, result
    assert result["sim_time_s"] >= 30.0 and result["events"][-1]["kind"] == "final", result
    assert "perception-blue exited (killed by SIGKILL); restart 1 in " in err, err[-3000:]
