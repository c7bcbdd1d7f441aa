"""Cost of recording: the same run with and without its rerun recording, side by side.

Goal (issue 5): recording a full run, time series at the physics rate and 3D
frames at >= 50 Hz, adds <= 10 % to the run's wall time. Each pair runs the
same scenario unrecorded and recorded back to back (alternating which goes
first), so the machine's load drifts equally over both; the ratio reported
is the median over pairs. Wall time covers the whole ``run_scenario`` call
(recorder set-up, static data, every flush, closing the file) except the
figures, which are the same either way. Process CPU time (main thread plus
rerun's encoder threads) is reported too: on a shared machine it is the
steadier of the two.

The plant is MuJoCo when this install has it (the case the goal is about:
the cheapest plant per step, so recording weighs most), else nonlinear3.
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

SCENARIO = Path(__file__).resolve().parents[1] / "scenarios" / "figure_eight.toml"
DURATION_S = 20.0
PAIRS = 5
GOAL_RATIO = 1.10


def _one(scenario, record: bool) -> tuple[float, float, int, int]:
    from concic.runner import run_scenario

    with tempfile.TemporaryDirectory() as out:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        result = run_scenario(scenario, out_dir=out, record=record, figures=False)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        size = (result.run_dir / "run.rrd").stat().st_size if record else 0
    return wall, cpu, size, len(result.time_s)


def main() -> dict:
    from concic.commands.demo import best_plant
    from concic.scenario import load_scenario

    plant = best_plant("mujoco")
    scenario = load_scenario(SCENARIO, [f"simulation.duration_s={DURATION_S}"], plant=plant)
    _one(scenario, True)  # warm-up: imports, rerun's threads, the plant's first compile
    wall_ratios, cpu_ratios, plain_walls, rec_walls = [], [], [], []
    size = steps = 0
    for i in range(PAIRS):
        order = (False, True) if i % 2 == 0 else (True, False)
        got = {rec: _one(scenario, rec) for rec in order}
        (w0, c0, _, steps), (w1, c1, size, _) = got[False], got[True]
        wall_ratios.append(w1 / w0)
        cpu_ratios.append(c1 / c0)
        plain_walls.append(w0)
        rec_walls.append(w1)
    wall_ratio = statistics.median(wall_ratios)
    extra_us = 1e6 * (statistics.median(rec_walls) - statistics.median(plain_walls)) / steps
    out = {
        "plant": plant,
        "scenario": SCENARIO.name,
        "sim_duration_s": DURATION_S,
        "physics_steps": steps,
        "record_3d_hz": scenario.simulation.record_3d_hz,
        "pairs": PAIRS,
        "wall_unrecorded_s": statistics.median(plain_walls),
        "wall_recorded_s": statistics.median(rec_walls),
        "wall_ratio_median": wall_ratio,
        "wall_ratios": wall_ratios,
        "cpu_ratio_median": statistics.median(cpu_ratios),
        "recording_cost_us_per_step": extra_us,
        "rrd_size_mb": size / 1e6,
        "goal_ratio": GOAL_RATIO,
        "goal_met": wall_ratio <= GOAL_RATIO,
    }
    print(
        f"recording on {plant}: wall x{wall_ratio:.3f} (median of {PAIRS} pairs, "
        f"{min(wall_ratios):.3f}..{max(wall_ratios):.3f}), CPU x{out['cpu_ratio_median']:.3f}, "
        f"{extra_us:.1f} us per physics step, {out['rrd_size_mb']:.1f} MB for {steps} steps; "
        f"goal <= x{GOAL_RATIO}: {'met' if out['goal_met'] else 'NOT met'}"
    )
    return out


if __name__ == "__main__":
    main()
