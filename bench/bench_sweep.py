"""Sweeps on the Dask executor: scaling with workers and the cost of scheduling and writing.

One run of this module measures, on the same 40-run analytical sweep (the figure 7.7 case
on the nonlinear2 plant, 4 s simulated, 40 initial offsets):

* ``speedup_2_vs_1``: elapsed time with 1 worker over elapsed time with 2 workers, each
  from the moment the (warmed-up) cluster is ready to the last row written. Goal >= 1.8.
* ``overhead``: with 1 worker, elapsed time over the sum of the runs' own wall times
  (measured inside the worker around the run, each run on its own also when the executor
  sends several in one Dask task), minus 1: what submitting, collecting and appending rows
  to the Parquet table add. Goal <= 0.05.
* ``utilization_2_workers``: with 2 workers, the sum of the runs' own wall times over
  2 x elapsed: how busy the executor keeps both workers. Unlike the speed-up it does not
  depend on how much CPU the machine has to spare for a second worker (on a shared
  machine at a load of 20 on 2 cores, a second worker adds no CPU and the speed-up says
  nothing about the executor).
* ``big_sweep_s``: a 1000-run sweep (25 offsets x 40 gains, 1 s simulated each) on 2
  workers, end to end from the command's start (validation, cluster start, runs, table):
  stated, not a ratio. ``BENCH_SWEEP_BIG=0`` skips it.

The machine is shared: the ratios are of one paired measurement each, taken back to back;
the load average is reported with them.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

BASE = """
name = "bench"
plant = "nonlinear2"
[vehicle]
preset = "tricycle"
[path]
shape = "line"
length_m = 20.0
[speed]
speed_mps = 1.0
[initial]
offset_m = 0.2
heading_error_deg = 10.0
[controller]
name = "nonlinear"
params = { g = 0.6, k_1 = 1.0, k_2 = 1.0 }
[simulation]
duration_s = 4.0
physics_dt_s = 0.001
control_dt_s = 0.01
"""


def _sweep(folder: Path, offsets: int, gains: int, duration_s: float = 4.0) -> Path:
    (folder / "base.toml").write_text(
        BASE.replace("duration_s = 4.0", f"duration_s = {duration_s}")
    )
    off = ", ".join(f"{0.01 + 0.3 * i / offsets:.5f}" for i in range(offsets))
    body = f'scenario = "base.toml"\n[parameters]\n"initial.offset_m" = [{off}]\n'
    if gains > 1:
        body += f'"controller.params.g" = {{ low = 0.3, high = 1.5, levels = {gains} }}\n'
    path = folder / f"sweep_{offsets}x{gains}.toml"
    path.write_text(body)
    return path


def _timed(sweep: Path, out: Path, workers: int) -> tuple[float, float, int]:
    """(elapsed from cluster ready to last row, sum of run wall times, rows)."""
    from concic.run.sweep_run import run_sweep

    marks: dict[str, float] = {}
    walls: list[float] = []

    def started(_executor) -> None:
        marks["start"] = time.perf_counter()

    def row(r: dict, _executor) -> None:
        walls.append(r["wall_time_s"])
        marks["end"] = time.perf_counter()

    run_sweep(sweep, out, workers=workers, on_start=started, on_row=row)
    return marks["end"] - marks["start"], sum(walls), len(walls)


def main() -> dict:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        sweep = _sweep(folder, 40, 1)
        t1, own1, n1 = _timed(sweep, folder / "w1", 1)
        t2, own2, _ = _timed(sweep, folder / "w2", 2)
        results.update(
            runs=n1,
            elapsed_1_worker_s=round(t1, 2),
            elapsed_2_workers_s=round(t2, 2),
            runs_own_time_1_worker_s=round(own1, 2),
            runs_own_time_2_workers_s=round(own2, 2),
            speedup_2_vs_1=round(t1 / t2, 3),
            overhead=round(t1 / own1 - 1.0, 4),
            utilization_2_workers=round(own2 / (2 * t2), 3),
            load_average=os.getloadavg()[0],
        )
        print(
            f"  40 runs: 1 worker {t1:.1f} s (runs' own {own1:.1f} s, overhead "
            f"{100 * (t1 / own1 - 1):.1f} %), 2 workers {t2:.1f} s: speed-up {t1 / t2:.2f}x "
            f"(goals >= 1.8x, <= 5 %); 2-worker utilization {own2 / (2 * t2):.2f}, "
            f"load average {os.getloadavg()[0]:.1f}"
        )
        if os.environ.get("BENCH_SWEEP_BIG", "1") != "0":
            from concic.run.sweep_run import run_sweep

            big = _sweep(folder, 25, 40, duration_s=1.0)
            t0 = time.perf_counter()
            report = run_sweep(big, folder / "big", workers=2)
            elapsed = time.perf_counter() - t0
            results.update(big_sweep_runs=report["runs_total"], big_sweep_s=round(elapsed, 1))
            print(f"  {report['runs_total']} runs on 2 workers: {elapsed:.0f} s end to end")
    return results


if __name__ == "__main__":
    main()
