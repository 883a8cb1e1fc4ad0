"""Start real service processes for tests and stop them with SIGTERM (then SIGKILL)."""

from __future__ import annotations

import os
import subprocess
import tempfile
from pathlib import Path

from pickbus.launch import terminate


class Proc:
    def __init__(self, name: str, popen: subprocess.Popen[bytes], log_path: Path) -> None:
        self.name = name
        self.popen = popen
        self.log_path = log_path

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")

    def alive(self) -> bool:
        return self.popen.poll() is None

    def stop(self, timeout_s: float = 10.0) -> int:
        return terminate(self.popen, timeout_s)


def start_proc(name: str, argv: list[str], env: dict[str, str] | None = None) -> Proc:
    fd, path = tempfile.mkstemp(prefix=f"pickbus-{name}-", suffix=".log")
    os.close(fd)
    out = open(path, "wb")
    popen = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, env=env or dict(os.environ))
    return Proc(name, popen, Path(path))
