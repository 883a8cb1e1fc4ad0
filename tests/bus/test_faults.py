"""Fault points armed from the environment of a real child process (``fault_env``): the child's
point fires as often as armed, and not at all without it. In process: tests/unit/test_faults.py."""

from __future__ import annotations

import subprocess
import sys

from pickbus.testing.faults import fault_env


def test_a_child_process_is_armed_from_its_environment() -> None:
    code = ("from pickbus import faults\n"
            "p = faults.point('child.fail', 'x')\n"
            "print([p.fire() for _ in range(4)])\n")
    env = {**fault_env("child.fail:3"), "PATH": ""}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[True, True, True, False]", out.stderr
    out = subprocess.run([sys.executable, "-c", code], env={"PATH": ""}, capture_output=True, text=True, timeout=60)
    assert out.stdout.strip() == "[False, False, False, False]", out.stderr
