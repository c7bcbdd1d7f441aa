"""One BLAS thread while concic works on its small matrices.

A run solves a handful of 4 x 4 to 10 x 10 problems (the gain schedule's Riccati
equations, the plant's stiffness check). A threaded OpenBLAS wakes its threads for each
of them: on a loaded 2-core machine ``scipy.linalg.solve_continuous_are`` of a 4 x 4 pair
took 8 ms instead of 0.7 ms, and a sweep's worker processes compete for the same cores.
``single_blas_thread()`` limits BLAS to one thread for the duration of a block and then
restores the caller's setting (threadpoolctl), so a notebook keeps its threaded BLAS
outside concic's runs. The CLI also sets ``OPENBLAS_NUM_THREADS=1`` before numpy loads.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager


@contextmanager
def single_blas_thread() -> Iterator[None]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1, user_api="blas"):
        yield
