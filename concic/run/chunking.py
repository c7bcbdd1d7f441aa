"""How many runs one Dask task carries: short runs go in chunks, so the scheduler's cost per
task (~2.5 ms of submitting, assigning, reporting and fetching the result, and as much again
of CPU in the client's process, which the workers share the cores with) is paid once per
chunk instead of once per run.

``Chunking.size`` picks the next chunk's length from what is known when it is submitted:

- adaptive (the default): a single run until one has finished, then as many runs as fit in
  ``target_s`` at the mean wall time of the runs finished so far; a run longer than
  ``target_s`` goes alone, as before chunking existed;
- guided: never more than ``remaining / (2 x threads)`` runs, so the chunks shrink towards
  the end of the queue and the last ones, one run each, even out the workers' finishing
  times (a single long chunk at the end would leave the other workers idle);
- ``runs = n``: exactly n runs per chunk (tests, and runs whose cost is known in advance).

The chunk's length never changes what a run computes: each run rebuilds its own scenario
and seed, in a worker process that ran other runs before it either way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from concic.core.errors import InputError


@dataclass(frozen=True)
class Chunking:
    """The executor's chunk sizes: ``target_s`` of expected run time per chunk, at most
    ``max_runs`` runs; ``runs`` fixes the size instead (``runs = 1``: no chunking)."""

    target_s: float = 0.5
    max_runs: int = 64
    runs: int | None = None

    def __post_init__(self) -> None:
        if not (self.target_s > 0) or not math.isfinite(self.target_s):
            raise InputError("chunking", "target_s", f"must be > 0 s, got {self.target_s}")
        for field in ("max_runs", "runs"):
            value = getattr(self, field)
            if value is None and field == "runs":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise InputError("chunking", field, f"must be an integer >= 1, got {value!r}")

    def size(self, remaining: int, threads: int, mean_run_s: float | None) -> int:
        """The next chunk's length (1 ..``remaining``) with ``remaining`` runs left to submit
        on ``threads`` worker threads, the finished runs taking ``mean_run_s`` (None: none
        finished yet)."""
        if remaining <= 0:
            return 0
        if self.runs is not None:
            return min(self.runs, remaining)
        if mean_run_s is None:
            return 1
        by_time = math.floor(self.target_s / max(mean_run_s, 1e-6))
        guided = math.ceil(remaining / (2 * max(threads, 1)))
        return max(1, min(by_time, guided, self.max_runs))
