"""Cost of recording: the same run with and without its rerun recording, side by side.

Goal (issue 5): recording a full run, time series at the physics rate and 3D
frames at >= 50 Hz, adds <= 10 % to the run's wall time. Each pair runs the
same scenario unrecorded and recorded back to back (alternating which goes
first), so the machine's load drifts equally over both; the ratio reported
is the ratio of each variant's fastest run (the run least disturbed by other
load on a shared machine), with the median of the per-pair ratios beside
it. Wall time covers the whole ``run_scenario`` call
(recorder set-up, static data, every flush, closing the file) except the
figures, which are the same either way. Process CPU time (main thread plus
rerun's encoder threads) is reported too: on a shared machine it is the
steadier of the two. On a quiet moment of the 2-core CI-class machine the
recording added about 5 % wall, 5.5 % main-thread CPU and 7.5 % process CPU
to the 45 s demo run on MuJoCo; with other jobs running the fastest-of-9
ratio scatters by about +/- 5 % between invocations.

The plant is MuJoCo when this install has it (the case the goal is about:
the cheapest plant per step, so recording weighs most), else nonlinear3.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

# the headline run as shipped (45 s of figure-eight, 45k physics steps)
SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "concic3_demo.toml"
PAIRS = 9
GOAL_RATIO = 1.10


def _one(scenario, record: bool) -> tuple[float, float, int, int]:
    from concic.runner import run_scenario

    with tempfile.TemporaryDirectory() as out:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result = run_scenario(scenario, out_dir=out, record=record, figures=False)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        size = (result.run_dir / "run.rrd").stat().st_size if record else 0
    return wall, cpu, size, len(result.time_s)


def main(pairs: int = PAIRS) -> dict:
    from concic.commands.demo import best_plant
    from concic.scenario import load_scenario

    plant = best_plant("mujoco")
    scenario = load_scenario(SCENARIO, plant=plant)
    _one(scenario, True)  # warm-up: imports, rerun's threads, the plant's first compile
    _one(scenario, False)
    wall_ratios, cpu_ratios, extra_us, plain_walls, rec_walls, plain_cpu, rec_cpu = (
        [] for _ in range(7)
    )
    size = steps = 0
    for i in range(pairs):
        order = (False, True) if i % 2 == 0 else (True, False)
        got = {rec: _one(scenario, rec) for rec in order}
        (w0, c0, _, steps), (w1, c1, size, _) = got[False], got[True]
        wall_ratios.append(w1 / w0)
        cpu_ratios.append(c1 / c0)
        extra_us.append(1e6 * (w1 - w0) / steps)
        plain_walls.append(w0)
        rec_walls.append(w1)
        plain_cpu.append(c0)
        rec_cpu.append(c1)
    wall_ratio = statistics.median(wall_ratios)
    cpu_ratio = statistics.median(cpu_ratios)
    out = {
        "plant": plant,
        "scenario": SCENARIO.name,
        "sim_duration_s": scenario.simulation.duration_s,
        "physics_steps": steps,
        "record_3d_hz": scenario.simulation.record_3d_hz,
        "pairs": pairs,
        "wall_unrecorded_median_s": statistics.median(plain_walls),
        "wall_recorded_median_s": statistics.median(rec_walls),
        "wall_ratio": wall_ratio,
        "wall_ratios": wall_ratios,
        "wall_ratio_fastest": min(rec_walls) / min(plain_walls),
        "cpu_ratio": cpu_ratio,
        "cpu_ratios": cpu_ratios,
        "cpu_ratio_fastest": min(rec_cpu) / min(plain_cpu),
        "recording_cost_us_per_step": statistics.median(extra_us),
        "rrd_size_mb": size / 1e6,
        "goal_ratio": GOAL_RATIO,
        "goal_met": wall_ratio <= GOAL_RATIO,
    }
    print(
        f"recording on {plant}: wall x{wall_ratio:.3f} (median of {pairs} pairs, range "
        f"{min(wall_ratios):.3f}..{max(wall_ratios):.3f}; fastest-of x"
        f"{out['wall_ratio_fastest']:.3f}), CPU x{cpu_ratio:.3f} (range {min(cpu_ratios):.3f}.."
        f"{max(cpu_ratios):.3f}; fastest-of x{out['cpu_ratio_fastest']:.3f}), "
        f"{out['recording_cost_us_per_step']:.2f} us per physics step, "
        f"{out['rrd_size_mb']:.1f} MB for {steps} steps; unrecorded run "
        f"{out['wall_unrecorded_median_s']:.2f} s; goal <= x{GOAL_RATIO}: "
        + ("met" if out["goal_met"] else "NOT met")
    )
    return out


if __name__ == "__main__":
    import sys

    main(int(sys.argv[1]) if len(sys.argv) > 1 else PAIRS)
