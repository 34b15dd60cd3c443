"""The numerical platform a run was computed on, and pinning it so that recordings replay bit for bit elsewhere.

numpy's float64 results depend, in their last bits, on the machine: OpenBLAS picks its kernels for the CPU
when it loads (a 3×3 product sums in another order on an AVX-512 machine than on an AVX2 one) and numpy
dispatches its loops to the widest SIMD the CPU has. A replay on the machine that recorded the run is
bit-identical; a golden run recorded on another machine differed here by up to 3.5e-11 N in a thrust over
2–10 s (the wire commands, float32, were identical).

:func:`pin_kernels` makes every x86-64 machine with AVX2 and FMA compute like one reference (OpenBLAS's
Haswell kernels, numpy without its AVX-512 loops). The tests and ``tools/make_golden.py`` call it before numpy
is imported; :func:`fingerprint` goes into every run's ``config.json`` (``versions.numerics``), so a replay
can tell whether it may expect identical rows.

This module must not import numpy at the top: it runs before numpy loads.
"""
from __future__ import annotations

import os
import platform

PINNED_ENV = {
    "OPENBLAS_CORETYPE": "Haswell",
    # numpy ≥ 2.4 names its AVX-512 groups X86_V4, AVX512_ICL, AVX512_SPR; earlier versions AVX512F … AVX512_SPR.
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX AVX512_CLX AVX512_CNL "
                                "AVX512_ICL AVX512_SPR",
}
"""The environment that pins the kernels (read when OpenBLAS and numpy load)."""


def _cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def can_pin() -> bool:
    """An x86-64 Linux machine that runs the reference kernels (AVX2 and FMA)."""
    return platform.machine() in ("x86_64", "AMD64") and {"avx2", "fma"} <= _cpu_flags()


def pin_kernels(environ=os.environ) -> bool:
    """Set :data:`PINNED_ENV` in ``environ`` where :func:`can_pin`; True if set. Call before numpy is imported."""
    if not can_pin():
        return False
    environ.update(PINNED_ENV)
    return True


def fingerprint() -> dict:
    """What decides the last bits of a float64 result here: machine, numpy version, its SIMD loops, BLAS kernels."""
    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
        simd = sorted(f for f in __cpu_dispatch__ if __cpu_features__.get(f))
    except ImportError:  # numpy < 2
        simd = None
    return {"machine": platform.machine(), "numpy": np.__version__, "simd": simd,
            "openblas_coretype": os.environ.get("OPENBLAS_CORETYPE")}
