"""Step rate of the MuJoCo testbed with tyre forces against the same model stepped bare.

Variants, measured interleaved in one run. The machine is shared and noisy,
so every round runs each variant once (in a rotating order) and the ratio is
taken per round (paired); reported are the median of those paired ratios and
the ratio of the best (least disturbed) rates.

* ``bare``: the plant's own compiled model (frictionless wheel contacts) in a
  fresh MjData, ``mujoco.mj_step(nstep=N)`` (a C loop), no tyre forces,
  sliding at 1 m/s;
* ``tyres``: ``MujocoPlant.step`` at 1 m/s in a gentle counter-phase turn:
  the compiled mj_step1 / speed loop / tyre kernel / mj_step2 loop;
* ``tyres_logged``: the same, filling the per-step signal buffer ``out``;
* ``loop_only``: the plant's compiled loop with the tyre kernel switched off,
  to show what the loop itself costs;
* ``tyres_fiala``, ``tyres_pacejka``: ``tyres`` with the vehicle's
  ``tyre_model`` set to the saturating laws (reported, no goal).

Goal (issue 3): ``tyres / bare >= 0.8`` with the default (linear) tyres.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import mujoco
import numpy as np

from concic.core.types import Pose2D, SteerCommand
from concic.plants.mujoco.plant import MujocoPlant
from concic.vehicles import PRESETS

N_STEPS = 10_000
ROUNDS = 15
SPEED_MPS = 1.0


def _bare(model: mujoco.MjModel) -> tuple[mujoco.MjData, Callable[[], None]]:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    data.qvel[0] = SPEED_MPS

    def run() -> None:
        mujoco.mj_step(model, data, nstep=N_STEPS)

    return data, run


def _plant_runner(plant: MujocoPlant, logged: bool):
    cmd = SteerCommand(0.05, -0.05, speed_mps=SPEED_MPS)
    out = np.zeros((N_STEPS, len(plant.signal_names))) if logged else None

    def run() -> None:
        plant.step(cmd, N_STEPS, out)

    return run


def main() -> dict:
    vehicle = PRESETS["concic3"]
    plant = MujocoPlant(vehicle, 0.001)
    bare_plant = MujocoPlant(vehicle, 0.001, tyre_forces=False)
    law_plants = {
        law: MujocoPlant(vehicle.replace(tyre_model=law), 0.001) for law in ("fiala", "pacejka")
    }
    _, bare = _bare(plant.model)
    runners = {
        "bare": bare,
        "tyres": _plant_runner(plant, logged=False),
        "tyres_logged": _plant_runner(plant, logged=True),
        "loop_only": _plant_runner(bare_plant, logged=False),
        **{f"tyres_{law}": _plant_runner(p, logged=False) for law, p in law_plants.items()},
    }
    plants = (plant, bare_plant, *law_plants.values())
    for p in plants:
        p.reset(Pose2D(), SPEED_MPS)
    for run in runners.values():  # warm-up: numba compilation, caches
        run()
    rates: dict[str, list[float]] = {k: [] for k in runners}
    order = list(runners)
    for r in range(ROUNDS):
        for p in plants:  # keep every variant near the start, at 1 m/s
            p.reset(Pose2D(), SPEED_MPS)
        for name in order[r % len(order) :] + order[: r % len(order)]:
            t0 = time.perf_counter()
            runners[name]()
            rates[name].append(N_STEPS / (time.perf_counter() - t0))
    med = {k: statistics.median(v) for k, v in rates.items()}
    best = {k: max(v) for k, v in rates.items()}

    def paired(name: str) -> float:
        return statistics.median(a / b for a, b in zip(rates[name], rates["bare"], strict=True))

    result = {
        "vehicle": vehicle.name,
        "physics_dt_s": plant.physics_dt_s,
        "steps_per_round": N_STEPS,
        "rounds": ROUNDS,
        "steps_per_s_median": {k: round(v) for k, v in med.items()},
        "steps_per_s_best": {k: round(v) for k, v in best.items()},
        "ratio_tyres_over_bare": paired("tyres"),
        "ratio_tyres_over_bare_best": best["tyres"] / best["bare"],
        "ratio_tyres_logged_over_bare": paired("tyres_logged"),
        "ratio_tyres_fiala_over_bare": paired("tyres_fiala"),
        "ratio_tyres_pacejka_over_bare": paired("tyres_pacejka"),
        "goal_ratio": 0.8,
    }
    result["goal_met"] = result["ratio_tyres_over_bare"] >= 0.8
    for k, v in med.items():
        print(
            f"  {k:13s} median {v / 1e3:6.1f} k steps/s ({1e6 / v:5.1f} us/step), "
            f"best {best[k] / 1e3:6.1f} k"
        )
    print(
        f"  ratio tyres/bare: paired median {result['ratio_tyres_over_bare']:.3f}, "
        f"best {result['ratio_tyres_over_bare_best']:.3f} (goal >= 0.8); fiala "
        f"{result['ratio_tyres_fiala_over_bare']:.3f}, pacejka "
        f"{result['ratio_tyres_pacejka_over_bare']:.3f}"
    )
    return result


if __name__ == "__main__":
    main()
