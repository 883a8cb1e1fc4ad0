"""One source of truth, the CLI: every verb of pickbus.cli.main answers --help, each in its own
process. The rest of the contract (generated code, the key table, the package layout):
tests/unit/test_contract.py."""

from __future__ import annotations

import subprocess
import sys

from pickbus.cli.main import VERBS


def test_every_verb_has_help() -> None:
    for verb in VERBS:
        r = subprocess.run([sys.executable, "-m", "pickbus.cli.main", verb, "--help"], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0 and "usage: pickbus" in r.stdout, (verb, r.stderr[-500:])
