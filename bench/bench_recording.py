"""Cost of recording: the same run with and without its rerun recording, side by side.

Goal (issue 5): recording a full run, time series at the physics rate and 3D
frames at >= 50 Hz, adds <= 10 % to the run's wall time. Each pair runs the
same scenario unrecorded and recorded back to back (alternating which goes
first), so the machine's load drifts equally over both; the headline ratios
(wall, and process CPU: main thread plus rerun's encoder and file-writer
threads) are the medians of the per-pair ratios, with each variant's
fastest-of ratio beside them. Wall time covers the whole ``run_scenario``
call (recorder set-up, static data, every flush, closing the file) except
the figures, which are the same either way.

On a shared 2-core machine the per-pair ratios scatter by +/- 10 % with
other jobs' load, more than the recording costs. So the bench also
attributes the cost directly, which load barely moves: the main thread's CPU
inside the recorder's calls, plus the CPU of every thread other than the
main one (rerun's batcher, encoder and file writer) beyond what the
unrecorded run's other threads use, both as a share of the unrecorded run's
CPU time.

Measured on the shared 2-core machine with other jobs running (load ~1.3),
11 pairs, before and after the direct arrow columns (recording.py): wall
x1.055 -> x1.019, CPU x1.079 -> x1.048, recorder CPU 49 + 54 ms -> 32 + 59 ms
(7.5 % -> 6.1 % of the run's CPU) for 17.4 MB. What is left is rerun's own
work: a row id per row on the main thread and, in the file writer, an LZ4 pass
over every byte (float64 samples do not compress) and the write.

With the full 3D scene (issue 14: MJCF geoms, wheel spin, force arrows coloured by load,
the trace as coloured points, preview points, one unit per plot) and the 3 s wall-time
flush, 3 pairs on the loaded machine: recorder CPU 56 ms main thread + 77 ms rerun threads
= 7.1 % of the unrecorded run's CPU, 19.0 MB; the wall ratios (x0.83-1.07) are load noise.

Session 5 (the unrecorded run is 2.5x faster since issue 11, so the same recorder cost
weighs 2.5x more): the preview points drawn per flushed block instead of every control step,
the series handed over as per-entity blocks, and every rerun call made on the recorder's
worker thread (concic.io.background). Five sessions under load 5-15: wall x1.107, x1.048,
x1.194, x1.019, x1.302 (the previous code interleaved at load 7: x1.234, x1.263); recorder
CPU 14-23 ms main thread (was 56-72 ms) + 121-157 ms worker and rerun threads = 14-16.5 % of
the unrecorded run's CPU (238 ms, 28 % in the session at load 12). The work moved off the
run's thread rather than vanished: on a machine without a free core the wall ratio follows
that total.

The plant is MuJoCo when this install has it (the case the goal is about:
the cheapest plant per step, so recording weighs most), else nonlinear3.
"""

from __future__ import annotations

import contextlib
import functools
import statistics
import tempfile
import time
from pathlib import Path

# the headline run as shipped (45 s of figure-eight, 45k physics steps)
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "concic3_demo.toml"
PAIRS = 9
GOAL_RATIO = 1.10
# every RunRecorder call the runner makes (send_blocks and send_marks were left out before,
# so their main-thread part counted nowhere)
_RECORDER_CALLS = (
    "__init__",
    "log_text",
    "log_path",
    "log_steer_limits",
    "send_series",
    "send_blocks",
    "send_frames",
    "send_marks",
    "close",
)


@contextlib.contextmanager
def _recorder_cpu(total: list[float]):
    """Add the main thread's CPU time spent inside RunRecorder calls to ``total[0]``."""
    from concic.io.recording import RunRecorder

    saved = {name: RunRecorder.__dict__[name] for name in _RECORDER_CALLS}

    def timed(method):
        @functools.wraps(method)
        def call(*args, **kwargs):
            cpu0 = time.thread_time()
            try:
                return method(*args, **kwargs)
            finally:
                total[0] += time.thread_time() - cpu0

        return call

    for name, method in saved.items():
        setattr(RunRecorder, name, timed(method))
    try:
        yield
    finally:
        for name, method in saved.items():
            setattr(RunRecorder, name, method)


def _one(scenario, record: bool) -> dict:
    from concic.run.runner import run_scenario

    in_recorder = [0.0]
    with tempfile.TemporaryDirectory() as out, _recorder_cpu(in_recorder):
        wall0, cpu0, main0 = time.perf_counter(), time.process_time(), time.thread_time()
        result = run_scenario(scenario, out_dir=out, record=record, figures=False)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        main = time.thread_time() - main0
        size = (result.run_dir / "run.rrd").stat().st_size if record else 0
    return {
        "wall": wall,
        "cpu": cpu,
        "other_threads": cpu - main,  # threads that ended are still in process_time
        "in_recorder": in_recorder[0],
        "size": size,
        "steps": len(result.time_s),
    }


def main(pairs: int = PAIRS) -> dict:
    from concic.cli.commands.demo import best_plant
    from concic.run.scenario import load_scenario

    plant = best_plant("mujoco")
    scenario = load_scenario(SCENARIO, plant=plant)
    _one(scenario, True)  # warm-up: imports, rerun's threads, the plant's first compile
    _one(scenario, False)
    plain, rec = [], []
    for i in range(pairs):
        order = (False, True) if i % 2 == 0 else (True, False)
        got = {recorded: _one(scenario, recorded) for recorded in order}
        plain.append(got[False])
        rec.append(got[True])

    def med(runs, key):
        return statistics.median(r[key] for r in runs)

    wall_ratios = [r["wall"] / p["wall"] for p, r in zip(plain, rec, strict=True)]
    cpu_ratios = [r["cpu"] / p["cpu"] for p, r in zip(plain, rec, strict=True)]
    steps = rec[0]["steps"]
    extra_us = [1e6 * (r["wall"] - p["wall"]) / steps for p, r in zip(plain, rec, strict=True)]
    attributed = [
        r["in_recorder"] + r["other_threads"] - p["other_threads"]
        for p, r in zip(plain, rec, strict=True)
    ]
    plain_cpu = med(plain, "cpu")
    wall_ratio, cpu_ratio = statistics.median(wall_ratios), statistics.median(cpu_ratios)
    out = {
        "plant": plant,
        "scenario": SCENARIO.name,
        "sim_duration_s": scenario.simulation.duration_s,
        "physics_steps": steps,
        "record_3d_hz": scenario.simulation.record_3d_hz,
        "pairs": pairs,
        "wall_unrecorded_median_s": med(plain, "wall"),
        "wall_recorded_median_s": med(rec, "wall"),
        "cpu_unrecorded_median_s": plain_cpu,
        "wall_ratio": wall_ratio,
        "wall_ratios": wall_ratios,
        "wall_ratio_fastest": min(r["wall"] for r in rec) / min(p["wall"] for p in plain),
        "cpu_ratio": cpu_ratio,
        "cpu_ratios": cpu_ratios,
        "cpu_ratio_fastest": min(r["cpu"] for r in rec) / min(p["cpu"] for p in plain),
        "recording_cost_us_per_step": statistics.median(extra_us),
        "recorder_main_thread_cpu_s": med(rec, "in_recorder"),
        "recorder_other_threads_cpu_s": statistics.median(
            r["other_threads"] - p["other_threads"] for p, r in zip(plain, rec, strict=True)
        ),
        "recorder_cpu_share": statistics.median(attributed) / plain_cpu,
        "rrd_size_mb": rec[0]["size"] / 1e6,
        "goal_ratio": GOAL_RATIO,
        "goal_met": wall_ratio <= GOAL_RATIO,
    }
    print(
        f"recording on {plant}: wall x{wall_ratio:.3f} (median of {pairs} pairs, range "
        f"{min(wall_ratios):.3f}..{max(wall_ratios):.3f}; fastest-of x"
        f"{out['wall_ratio_fastest']:.3f}), CPU x{cpu_ratio:.3f} (range {min(cpu_ratios):.3f}.."
        f"{max(cpu_ratios):.3f}; fastest-of x{out['cpu_ratio_fastest']:.3f}), "
        f"{out['recording_cost_us_per_step']:.2f} us wall per physics step; recorder CPU "
        f"{1e3 * out['recorder_main_thread_cpu_s']:.0f} ms main thread + "
        f"{1e3 * out['recorder_other_threads_cpu_s']:.0f} ms recorder worker + rerun threads = "
        f"{100 * out['recorder_cpu_share']:.1f} % of the unrecorded run's "
        f"{plain_cpu:.2f} s CPU; {out['rrd_size_mb']:.1f} MB for {steps} steps; "
        f"unrecorded run {out['wall_unrecorded_median_s']:.2f} s wall; goal <= x{GOAL_RATIO}: "
        + ("met" if out["goal_met"] else "NOT met")
    )
    return out


if __name__ == "__main__":
    import sys

    main(int(sys.argv[1]) if len(sys.argv) > 1 else PAIRS)
