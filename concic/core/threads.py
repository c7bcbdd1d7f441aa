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

import functools
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any


@functools.cache
def _blas_libraries() -> Any:
    """threadpoolctl's inventory of the process's thread pools, taken once: building it
    scans every loaded library (0.4 ms), limiting through it costs 0.02 ms, and a short
    sweep run enters ``single_blas_thread`` three times. numpy, and with it its BLAS, is
    loaded before any run asks."""
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


@contextmanager
def single_blas_thread() -> Iterator[None]:
    with _blas_libraries().limit(limits=1, user_api="blas"):
        yield
