"""The compiled RK4 of the bicycle plants: equal to solve_ivp, and never silently unstable."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from concic.core.errors import SimulationError
from concic.core.types import Pose2D, SteerCommand, signal_names
from concic.plants import make_plant
from concic.plants.analytic import rk4
from concic.vehicles import PRESETS

V3 = PRESETS["concic3"]
DT = 0.001
N_SUB = 10  # physics steps per control step


def scaled(vehicle, factor):
    """The vehicle with every mass and inertia scaled: the tyre modes speed up as 1/factor."""
    return vehicle.replace(
        mass_kg=vehicle.mass_kg * factor,
        sprung_mass_kg=vehicle.sprung_mass_kg * factor,
        yaw_inertia_kgm2=vehicle.yaw_inertia_kgm2 * factor,
        roll_inertia_kgm2=vehicle.roll_inertia_kgm2 * factor,
    )


def drive(plant, duration_s=3.0, speed=1.0):
    """A sine steer on both axles and a speed step, held per control step; all physics rows."""
    plant.reset(Pose2D(0.0, 0.0, 0.3), speed)
    n_ctrl = round(duration_s / (N_SUB * DT))
    rows = np.empty((n_ctrl * N_SUB, len(signal_names(plant.wheel_names))))
    for k in range(n_ctrl):
        t = k * N_SUB * DT
        steer = 0.15 * math.sin(2.0 * math.pi * 0.7 * t)
        cmd = SteerCommand(steer, -0.5 * steer, speed_mps=speed + 0.5 * (t > 1.0))
        plant.step(cmd, N_SUB, rows[k * N_SUB : (k + 1) * N_SUB])
    return rows


@pytest.mark.parametrize("kind", ["nonlinear3", "nonlinear2"])
def test_rk4_equals_a_tight_solve_ivp_solution(kind):
    """The stated tolerance: within 1e-6 in every signal row over 3 s at the 1 ms physics step
    (RK4's global error is O(h^4); a tight RK45 is the independent reference)."""
    fast = make_plant(kind, V3, DT)
    ref = make_plant(kind, V3, DT, integrator="solve_ivp", rtol=1e-11, atol=1e-12)
    assert fast.compiled and not ref.compiled
    a, b = drive(fast), drive(ref)
    scale = np.maximum(1.0, np.max(np.abs(b), axis=0))
    assert np.max(np.abs(a - b) / scale) < 1e-6
    # the run really moved: a metre and a half travelled, the yaw rate swung
    assert a[-1, 0] > 1.5 and np.ptp(a[:, 5]) > 0.1


def test_a_stiff_vehicle_is_substepped_and_matches_lsoda():
    stiff = scaled(V3, 1e-3)  # 150 g: tyre modes near 10^4 1/s
    plant = make_plant("nonlinear3", stiff, DT)
    plant.reset(Pose2D(), 1.0)
    rho = plant.stiffness_per_s()
    assert rho * DT > rk4.STABLE_H_LAMBDA  # one RK4 step per physics step would be unstable
    assert plant.substeps == math.ceil(rho * DT / rk4.STABLE_H_LAMBDA) and not plant.stiff_fallback
    ref = make_plant("nonlinear3", stiff, DT, integrator="solve_ivp", method="LSODA", rtol=1e-10)
    a, b = drive(plant, 1.0), drive(ref, 1.0)
    scale = np.maximum(1.0, np.max(np.abs(b), axis=0))
    assert np.max(np.abs(a - b) / scale) < 1e-5


def test_without_the_stiffness_check_rk4_would_blow_up(monkeypatch):
    """The check is what keeps the stiff vehicle stable: one substep per physics step diverges."""
    monkeypatch.setattr(rk4, "substeps_for", lambda rho, dt: 1)
    plant = make_plant("nonlinear3", scaled(V3, 1e-3), DT)
    with pytest.raises(SimulationError):
        drive(plant, 1.0)


def test_a_vehicle_too_stiff_for_substeps_goes_to_lsoda_and_stays_quick():
    plant = make_plant("nonlinear3", scaled(V3, 1e-6), DT)
    plant.reset(Pose2D(), 1.0)
    assert plant.stiff_fallback
    t0 = time.perf_counter()
    rows = drive(plant, 0.2)
    assert time.perf_counter() - t0 < 20.0  # RK45 on this model takes hours
    assert np.all(np.isfinite(rows)) and rows[-1, 0] > 0.15


@pytest.mark.parametrize("kind", ["nonlinear3", "nonlinear2"])
def test_a_saturating_tyre_law_is_not_integrated_with_the_linear_compiled_tyres(kind):
    """The kernel has the linear tyre only: a Fiala car turning hard must still keep its lateral
    acceleration under mu g (the linear tyre would give about 10 m/s^2 here, above 7.85)."""
    v = PRESETS["car_us"].replace(tyre_model="fiala")
    plant = make_plant(kind, v, DT)
    plant.reset(Pose2D(), 20.0)
    for _ in range(100):
        s = plant.step(SteerCommand(0.1, speed_mps=20.0), 10)
    mu_g = v.tyre_friction_coefficient * 9.81
    assert 0.8 * mu_g < s.lateral_accel_mps2 <= mu_g * (1.0 + 1e-6)
