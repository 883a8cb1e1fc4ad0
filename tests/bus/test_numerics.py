"""pickbus pins numpy's and OpenBLAS's kernels before numpy is imported (pickbus.numerics), so a
lockstep match plays the same on every x86-64 CPU; a value the environment already has wins."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from pickbus import numerics

_PROBE = ("import json, pickbus, numpy; from numpy._core._multiarray_umath import __cpu_features__ as f; "
          "import os; print(json.dumps({'v4': f.get('X86_V4'), 'avx512_icl': f.get('AVX512_ICL'), "
          "'env': {k: os.environ.get(k) for k in pickbus.numerics.PINNED}}))")


def _probe(env: dict[str, str]) -> dict[str, object]:
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


@pytest.mark.skipif(os.uname().machine != "x86_64", reason="the pin is for x86-64")
def test_a_pickbus_process_uses_no_avx512_numpy_kernels_and_children_inherit_the_pin() -> None:
    env = {k: v for k, v in os.environ.items() if k not in numerics.PINNED}
    got = _probe(env)
    assert got["v4"] is False and got["avx512_icl"] is False, got   # off even where the CPU has them
    pinned = got["env"]
    assert isinstance(pinned, dict)
    assert pinned["NPY_DISABLE_CPU_FEATURES"] == numerics.PINNED["NPY_DISABLE_CPU_FEATURES"]
    assert pinned["LP_NATIVE_VECTOR_WIDTH"] == "256"
    if {"avx2", "fma"} <= numerics._cpu_flags():
        assert pinned["OPENBLAS_CORETYPE"] == "Haswell"


def test_a_value_the_environment_sets_wins(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("OPENBLAS_CORETYPE", "Sandybridge")
    monkeypatch.delenv("LP_NATIVE_VECTOR_WIDTH", raising=False)
    numerics.pin()
    assert os.environ["OPENBLAS_CORETYPE"] == "Sandybridge"
    if os.uname().machine == "x86_64":
        assert os.environ["LP_NATIVE_VECTOR_WIDTH"] == "256"
