"""BLAS thread control.

The pipeline issues many small BLAS calls (Lanczos steps, 30×30 products, GEMM blocks). On the
2 shared cores of the benchmark machine threaded BLAS made a match 2-5x slower than one thread
(contention and spin-waiting), so the library runs its numerical core single-threaded.
"""

from __future__ import annotations

import contextlib
from typing import Any

__all__ = ["single_thread_blas"]


def single_thread_blas() -> Any:
    """Context manager limiting BLAS / OpenMP pools to one thread (no-op without threadpoolctl)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl ships with scikit-learn
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")
