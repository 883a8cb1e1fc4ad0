"""The same arithmetic on every x86-64 machine: numpy's and OpenBLAS's kernels pinned before first use.

numpy picks its SIMD kernels (``X86_V3`` AVX2, ``X86_V4`` / ``AVX512_*``) and OpenBLAS its matrix
kernels (Haswell, SkylakeX, ...) by the CPU it runs on, at import. The kernels sum in different
orders, so a result can differ in its last bits from one CPU to another, and a lockstep match, which
is a function of its inputs to the bit, then plays another match: the same code and seed scored
69,006.0 (command hash ``866eb80d...``) on one 2-core VM and 69,006.3 (``07942ede...``) on an
AVX-512 one, until numpy's AVX-512 kernels were disabled there.

:func:`pin` (run by ``import pickbus``, before numpy is imported by anything of pickbus's) sets,
unless the environment already says otherwise: ``NPY_DISABLE_CPU_FEATURES`` to the AVX-512 groups
(numpy uses at most its AVX2 kernels), ``OPENBLAS_CORETYPE=Haswell`` on a CPU with AVX2 and FMA
(the kernels OpenBLAS picks on AVX2 and on AMD Zen CPUs; an Intel AVX-512 CPU would pick SkylakeX's),
and ``LP_NATIVE_VECTOR_WIDTH=256`` (Mesa's llvmpipe renderer: its default on AVX CPUs). Every
child process inherits them. A CPU without AVX2 and FMA (older than 2013) keeps OpenBLAS's own
choice and may play other matches. The cost: numpy's AVX-512 loops are not used (pickbus's arrays
are small: 7 joints, 4x4 transforms).
"""

from __future__ import annotations

import os
import sys

__all__ = ["pin", "PINNED"]

#: the variables :func:`pin` sets (when unset) and their values; OpenBLAS's only with AVX2 and FMA
PINNED = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    "OPENBLAS_CORETYPE": "Haswell",
    "LP_NATIVE_VECTOR_WIDTH": "256",
}


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def pin() -> None:
    """Set the variables of :data:`PINNED` that are unset (x86-64 Linux only; see the module doc)."""
    if not sys.platform.startswith("linux") or os.uname().machine not in ("x86_64", "AMD64"):
        return
    os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", PINNED["NPY_DISABLE_CPU_FEATURES"])
    os.environ.setdefault("LP_NATIVE_VECTOR_WIDTH", PINNED["LP_NATIVE_VECTOR_WIDTH"])
    if {"avx2", "fma"} <= _cpu_flags():
        os.environ.setdefault("OPENBLAS_CORETYPE", PINNED["OPENBLAS_CORETYPE"])
