"""The closed loop's speed, as ratios against baselines measured in the same run (issue 11).

* ``mujoco_loop_vs_bare``: physics steps per second of a closed-loop MuJoCo run
  (the circle scenario's LQR, tyre forces, recording buffers; no files) over
  those of ``mujoco.mj_step(nstep=N)`` on the same model for the same number
  of steps. Goal >= 0.7.
* ``analytic_vs_python_control``: the same open-loop manoeuvre (steer sine,
  constant drive force) on the nonlinear bicycle 3-DOF model, driven through a
  ``ClosedLoop`` on the compiled-RK4 ``nonlinear3`` plant, against python-control's
  ``input_output_response`` of ``concic.dynamics.nonlinear.bicycle_iosystem``.
  Goal >= 20.
* ``per_step_vs_pythonrobotics``: time per control step of PythonRobotics'
  ``lqr_steer_control`` algorithm, re-implemented here as that script does it
  (kinematic bicycle, a discrete Riccati equation iterated every step, the
  nearest course point searched over the whole course in Python), over
  concic's control step (the runner's loop: nonlinear3 plant, shipped LQR, sensor,
  recording buffers; set-up and summary excluded) on the same circle.
  Goal >= 30.
* ``fixed_cost_s`` (absolute, not a ratio): wall time of a fresh interpreter
  importing concic and running the 0.1 s circle scenario with nothing written,
  caches warm, once on the kinematic plant and once on MuJoCo (each the min of
  three processes after a warm-up), also with OPENBLAS_NUM_THREADS=1 as
  ``concic run`` sets it. Goal <= 0.8 s each.

Each ratio is the median of paired rounds (both sides timed back to back).
"""

from __future__ import annotations

import math
import os
import statistics
import subprocess
import sys
import time

import numpy as np

from concic.core.resources import scenarios_dir
from concic.core.types import SteerCommand
from concic.plants import make_plant
from concic.run.closed_loop import ClosedLoop
from concic.run.runner import simulate
from concic.run.scenario import load_scenario

ROUNDS = 3


def _timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def mujoco_loop_vs_bare() -> dict:
    import mujoco

    scenario = load_scenario(scenarios_dir() / "circle.toml", ("simulation.duration_s=10.0",))
    plant = make_plant("mujoco", scenario.vehicle, scenario.simulation.physics_dt_s)
    simulate(scenario, plant=plant)  # compile
    n_steps = round(scenario.simulation.duration_s / scenario.simulation.physics_dt_s)
    model = plant.model
    data = mujoco.MjData(model)
    ratios, loops, bares = [], [], []
    for _ in range(ROUNDS):
        loop = _timed(lambda: simulate(scenario, plant=plant))
        mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
        bare = _timed(lambda: mujoco.mj_step(model, data, nstep=n_steps))
        loops.append(loop)
        bares.append(bare)
        ratios.append(bare / loop)
    return {
        "ratio": statistics.median(ratios),
        "goal": 0.7,
        "loop_s": min(loops),
        "bare_s": min(bares),
        "physics_steps": n_steps,
    }


def _manoeuvre(duration_s: float, control_dt_s: float) -> np.ndarray:
    t = control_dt_s * np.arange(round(duration_s / control_dt_s))
    return 0.1 * np.sin(2.0 * math.pi * 0.5 * t)


def analytic_vs_python_control() -> dict:
    import control

    from concic.dynamics import nonlinear as nl
    from concic.paths.shapes import straight
    from concic.vehicles import PRESETS

    vehicle = PRESETS["concic3"]
    duration, control_dt, dt = 5.0, 0.01, 0.001
    steer = _manoeuvre(duration, control_dt)
    force_n = vehicle.rolling_resistance * vehicle.weight_n  # holds the speed about level
    torque = (force_n / 2 * vehicle.wheel_radius_m,) * 2
    plant = make_plant("nonlinear3", vehicle, dt, steer_lag=False)

    def concic_run() -> None:
        loop = ClosedLoop(
            plant,
            straight(20.0),
            vehicle,
            duration_s=duration,
            control_dt_s=control_dt,
            speed_mps=1.0,
            stop_at_path_end=False,
        )
        loop.reset()
        for d in steer:
            loop.step(SteerCommand(float(d), float(-d), drive_torque_nm=torque))

    params = nl.BicycleParams(vehicle)
    system = nl.bicycle_iosystem(params)
    t = dt * np.arange(round(duration / dt) + 1)
    held = np.repeat(steer, round(control_dt / dt))
    held = np.append(held, held[-1])
    n_front = sum(1 for w in vehicle.wheels() if w.driven and w.x_m > 0)
    share = force_n / sum(1 for w in vehicle.wheels() if w.driven)
    u = np.vstack(
        [held, -held, np.full_like(t, share * n_front), np.full_like(t, share * (2 - n_front))]
        + [np.zeros_like(t)] * 2
    )
    x0 = np.zeros(len(nl.bicycle_state_names(params)))
    x0[nl.I_VU] = 1.0

    def python_control_run() -> None:
        control.input_output_response(system, t, u, x0)

    concic_run()  # compile
    ratios, ours, theirs = [], [], []
    for _ in range(ROUNDS):
        a = _timed(concic_run)
        b = _timed(python_control_run)
        ours.append(a)
        theirs.append(b)
        ratios.append(b / a)
    return {
        "ratio": statistics.median(ratios),
        "goal": 20.0,
        "concic_s": min(ours),
        "python_control_s": min(theirs),
        "concic_x_real_time": duration / min(ours),
    }


# --- PythonRobotics' lqr_steer_control, as that script computes it ---------------------------


def _pr_solve_dare(a, b, q, r, max_iter=150, eps=0.01):
    x = q
    for _ in range(max_iter):
        xn = a.T @ x @ a - a.T @ x @ b @ np.linalg.inv(r + b.T @ x @ b) @ b.T @ x @ a + q
        if (abs(xn - x)).max() < eps:
            break
        x = xn
    return xn


def _pr_angle(angle):
    return (angle + math.pi) % (2 * math.pi) - math.pi


def _pr_run(cx, cy, cyaw, ck, n_steps, dt, wheelbase, speed):
    """The script's loop: nearest point over the whole course, DARE iterated each step."""
    x, y, yaw, v = cx[0], cy[0] + 0.1, cyaw[0], speed
    pe = pth_e = 0.0
    q, r = np.eye(4), np.eye(1)
    for _ in range(n_steps):
        dxl = [x - icx for icx in cx]
        dyl = [y - icy for icy in cy]
        d = [idx**2 + idy**2 for (idx, idy) in zip(dxl, dyl, strict=True)]
        mind = min(d)
        ind = d.index(mind)
        mind = math.sqrt(mind)
        angle = _pr_angle(cyaw[ind] - math.atan2(cy[ind] - y, cx[ind] - x))
        e = -mind if angle < 0 else mind
        th_e = _pr_angle(yaw - cyaw[ind])
        a = np.zeros((4, 4))
        a[0, 0], a[0, 1], a[1, 2], a[2, 2], a[2, 3] = 1.0, dt, v, 1.0, dt
        b = np.zeros((4, 1))
        b[3, 0] = v / wheelbase
        xm = _pr_solve_dare(a, b, q, r)
        k = np.linalg.inv(b.T @ xm @ b + r) @ (b.T @ xm @ a)
        state = np.array([[e], [(e - pe) / dt], [th_e], [(th_e - pth_e) / dt]])
        delta = math.atan2(wheelbase * ck[ind], 1) + _pr_angle((-k @ state)[0, 0])
        pe, pth_e = e, th_e
        x += v * math.cos(yaw) * dt
        y += v * math.sin(yaw) * dt
        yaw += v / wheelbase * math.tan(delta) * dt


def per_step_vs_pythonrobotics() -> dict:
    scenario = load_scenario(
        scenarios_dir() / "circle.toml", ("plant=nonlinear3", "simulation.duration_s=10.0")
    )
    plant = make_plant(scenario.plant, scenario.vehicle, scenario.simulation.physics_dt_s)
    simulate(scenario, plant=plant)  # compile
    n_ctrl = round(scenario.simulation.duration_s / scenario.simulation.control_dt_s)
    from concic.paths import make_path

    path = make_path({"shape": "circle", "radius_m": 3.0}, "bench")
    s = np.arange(0.0, path.length_m, 0.1)  # the script's course: a point every 0.1 m
    states = path.states(s)
    cx, cy, cyaw, ck = (states[:, j].tolist() for j in range(4))
    wheelbase = scenario.vehicle.wheelbase_m
    n_pr = 300
    from concic.run.runner import build_loop

    def concic_steps() -> float:
        """Seconds per control step of the runner's own loop (set-up and summary excluded)."""
        loop, _ = build_loop(scenario, plant=plant)
        loop.reset()
        t0 = time.perf_counter()
        while not loop.done:
            loop.step()
        return (time.perf_counter() - t0) / n_ctrl

    ratios, ours, theirs = [], [], []
    for _ in range(ROUNDS):
        a = concic_steps()
        b = _timed(lambda: _pr_run(cx, cy, cyaw, ck, n_pr, 0.1, wheelbase, 1.0)) / n_pr
        ours.append(a)
        theirs.append(b)
        ratios.append(b / a)
    return {
        "ratio": statistics.median(ratios),
        "goal": 30.0,
        "concic_us_per_step": 1e6 * min(ours),
        "pythonrobotics_us_per_step": 1e6 * min(theirs),
    }


def _fresh_run_s(plant: str, env: dict | None = None) -> float:
    """Min wall time of ROUNDS fresh interpreters running the 0.1 s circle on ``plant``
    (imports, scenario load, model build, cached kernels, first steps), after one warm-up."""
    code = (
        "from concic.run.runner import run_scenario;"
        "from concic.core.resources import scenarios_dir;"
        f"run_scenario(scenarios_dir() / 'circle.toml', overrides=('plant={plant}',"
        "'simulation.duration_s=0.1'), record=False, figures=False)"
    )
    runs = []
    for _ in range(ROUNDS + 1):  # the first warms the caches (numba's, the OS's)
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=env)
        runs.append(time.perf_counter() - t0)
    return min(runs[1:])


def fixed_cost_s() -> dict:
    # `concic run` sets OPENBLAS_NUM_THREADS=1 (concic.cli.main); a Python caller of
    # run_scenario keeps OpenBLAS's threads, which make the LQR designs' small LAPACK calls
    # several times slower on a busy machine: both are reported
    one_thread = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return {
        "kinematic_s": _fresh_run_s("kinematic"),
        "mujoco_s": _fresh_run_s("mujoco"),
        "kinematic_one_blas_thread_s": _fresh_run_s("kinematic", one_thread),
        "mujoco_one_blas_thread_s": _fresh_run_s("mujoco", one_thread),
        "goal_s": 0.8,
    }


def main() -> dict:
    results = {}
    for name, fn in (
        ("per_step_vs_pythonrobotics", per_step_vs_pythonrobotics),
        ("analytic_vs_python_control", analytic_vs_python_control),
        ("mujoco_loop_vs_bare", mujoco_loop_vs_bare),
        ("fixed_cost_s", fixed_cost_s),
    ):
        results[name] = fn()
        print(f"  {name}: {results[name]}", flush=True)
    return results
