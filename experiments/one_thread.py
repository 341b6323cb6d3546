"""Import first: limits BLAS, OpenMP and numba to one thread (unless the caller set a count),
before numpy or numba load, so that every speed figure is per core; `THREADS` is the count in
force, which the bench rows report."""

from __future__ import annotations

import os

THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")
for _var in THREAD_VARIABLES:
    os.environ.setdefault(_var, "1")

THREADS = max(int(os.environ[var]) for var in THREAD_VARIABLES)
