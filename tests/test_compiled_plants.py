"""The compiled kinematic (RK4) and linear (exact ZOH) plants: equal to solve_ivp, never unstable.

The reference is each plant's own ``integrator="solve_ivp"`` path (the Python
models of ``concic.dynamics``) at a tight tolerance, an independent
implementation of the same equations.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from concic.core.errors import SimulationError
from concic.core.types import Pose2D, SteerCommand, WheelSpeedCommand, signal_names
from concic.plants import make_plant
from concic.plants.analytic import linear_zoh, rk4
from concic.vehicles import PRESETS

DT = 0.001
N_SUB = 10  # physics steps per control step
STEERED = ("concic3", "tricycle", "car_us")  # the double_steer, tricycle and car layouts


def drive(plant, vehicle, duration_s=1.5, n_sub=N_SUB):
    """A sine steer on both axles (wheel-speed difference for diffdrive) and a 0.5 m/s speed
    step, held per control step; every physics row. The speed step is small enough that the
    speed loop's force does not saturate (a kink in the model, where a fixed step loses order)."""
    speed = vehicle.nominal_speed_mps
    plant.reset(Pose2D(0.0, 0.0, 0.3), speed)
    dt = plant.physics_dt_s
    n_ctrl = round(duration_s / (n_sub * dt))
    rows = np.empty((n_ctrl * n_sub, len(signal_names(plant.wheel_names))))
    for k in range(n_ctrl):
        t = k * n_sub * dt
        steer = 0.15 * math.sin(2.0 * math.pi * 0.7 * t)
        if vehicle.layout == "diffdrive":
            w = speed / vehicle.wheel_radius_m
            cmd = WheelSpeedCommand(w * (1.0 - steer), w * (1.0 + 2.0 * steer))
        else:
            cmd = SteerCommand(steer, -0.5 * steer, speed_mps=speed + 0.5 * (t > 0.5))
        plant.step(cmd, n_sub, rows[k * n_sub : (k + 1) * n_sub])
    return rows


def relative_error(a, b):
    """Largest difference per signal, relative to that signal's size (at least 1)."""
    return float(np.max(np.abs(a - b) / np.maximum(1.0, np.max(np.abs(b), axis=0))))


CASES = [
    (kind, name, lag)
    for kind in ("kinematic", "linear3", "linear2")
    for name in STEERED
    for lag in (True, False)
] + [("kinematic", "diffdrive", False)]


@pytest.mark.parametrize(("kind", "name", "lag"), CASES)
def test_compiled_plant_equals_a_tight_solve_ivp_solution(kind, name, lag):
    """The stated tolerance: within 1e-8 of each signal's size in every physics row over 1.5 s
    at the 1 ms step (RK4 and Simpson: O(h^4); the ZOH part is exact)."""
    v = PRESETS[name]
    fast = make_plant(kind, v, DT, steer_lag=lag)
    ref = make_plant(kind, v, DT, steer_lag=lag, integrator="solve_ivp", rtol=1e-11, atol=1e-12)
    assert fast.compiled and not ref.compiled
    a, b = drive(fast, v), drive(ref, v)
    assert relative_error(a, b) < 1e-8
    # the run really moved: it travelled and turned
    assert math.hypot(a[-1, 0], a[-1, 1]) > 1.2 * v.nominal_speed_mps
    assert np.ptp(a[:, 5]) > 0.05


def test_integrator_choice_is_checked():
    from concic.core.errors import InputError

    with pytest.raises(InputError) as err:
        make_plant("linear2", PRESETS["concic3"], DT, integrator="rk4")
    assert err.value.field == "integrator" and "'zoh'" in err.value.message
    with pytest.raises(InputError):
        make_plant("kinematic", PRESETS["concic3"], DT, integrator="euler")
    assert not make_plant("nonlinear4w", PRESETS["concic3"], DT, integrator="solve_ivp").compiled


def lagged(tau_s):
    return PRESETS["concic3"].replace(steer_lag_s=tau_s)


def test_a_short_steering_lag_is_substepped_and_matches_lsoda():
    """tau = 1 ms at a 10 ms physics step: h / tau = 10, far outside RK4's stability region."""
    plant = make_plant("kinematic", lagged(1e-3), 0.01)
    plant.reset(Pose2D(), 1.0)
    rho = plant.stiffness_per_s()
    assert rho == pytest.approx(1e3, rel=1e-6)  # the lag's 1 / tau
    assert plant.substeps == math.ceil(rho * 0.01 / rk4.STABLE_H_LAMBDA)
    assert not plant.stiff_fallback
    ref = make_plant(
        "kinematic", lagged(1e-3), 0.01, integrator="solve_ivp", method="LSODA", rtol=1e-10
    )
    a, b = drive(plant, lagged(1e-3), n_sub=2), drive(ref, lagged(1e-3), n_sub=2)
    # pose, speed, steer angles; a_y holds the lag's rate (cmd - delta) / tau, whose
    # transient RK4 at h / tau = 2 resolves only roughly
    cols = [0, 1, 2, 3, 4, 5, 8, 9]
    assert relative_error(a[:, cols], b[:, cols]) < 2e-3


def test_without_the_stiffness_check_the_kinematic_rk4_would_blow_up(monkeypatch):
    monkeypatch.setattr(rk4, "substeps_for", lambda rho, dt: 1)
    plant = make_plant("kinematic", lagged(1e-3), 0.01)
    with pytest.raises(SimulationError):
        drive(plant, lagged(1e-3), n_sub=2)


def test_a_lag_too_short_for_substeps_goes_to_lsoda():
    plant = make_plant("kinematic", lagged(1e-5), 0.01)
    plant.reset(Pose2D(), 1.0)
    assert plant.stiff_fallback
    rows = drive(plant, lagged(1e-5), duration_s=0.5, n_sub=2)
    steer = 0.15 * np.sin(2.0 * math.pi * 0.7 * 0.02 * np.floor(np.arange(len(rows)) / 2))
    # the lag has settled within each physics step: the angle is the held command
    np.testing.assert_allclose(rows[:, 8], steer, atol=1e-9)


@pytest.mark.parametrize("kind", ["linear3", "linear2"])
def test_linear_zoh_is_exact_for_a_lag_far_shorter_than_the_step(kind):
    """The ZOH step has no stability limit: tau = 10 us at a 10 ms step needs no substeps
    and no fallback, and matches LSODA (the position quadrature only sees the slow modes)."""
    v = lagged(1e-5)
    plant = make_plant(kind, v, 0.01)
    plant.reset(Pose2D(), 1.0)
    assert plant.substeps <= 2 and not plant.stiff_fallback
    ref = make_plant(kind, v, 0.01, integrator="solve_ivp", method="LSODA", rtol=1e-10, atol=1e-12)
    a, b = drive(plant, v, n_sub=2), drive(ref, v, n_sub=2)
    assert relative_error(a, b) < 1e-5
    assert np.ptp(a[:, 5]) > 0.05


def test_linear_zoh_discretisation_is_the_exact_solution_of_a_scalar_lag():
    """x' = -x / tau + u / tau: Phi = exp(-h / tau), Gamma = 1 - exp(-h / tau)."""
    tau, h = 0.03, 0.01
    phi_gamma = linear_zoh.discretise(np.array([[-1.0 / tau]]), np.array([[1.0 / tau]]), h)
    np.testing.assert_allclose(phi_gamma, [[math.exp(-h / tau), 1.0 - math.exp(-h / tau)]])


@pytest.mark.parametrize("kind", ["nonlinear3", "kinematic"])
def test_a_held_torque_command_drives_again_after_a_speed_command(kind):
    """(M a = 2 T / r - f_r W) straight ahead, each time the same torque tuple comes back
    (the plant keeps the last torques' wheel forces: the mode must still switch)."""
    v = PRESETS["concic3"]
    plant = make_plant(kind, v, DT)
    plant.reset(Pose2D(), 1.0)
    torques = (2.0, 2.0)
    expected = (2 * 2.0 / v.wheel_radius_m - v.rolling_resistance * v.weight_n) / v.mass_kg
    for _ in range(2):
        s1 = plant.step(SteerCommand(drive_torque_nm=torques), 20)
        s2 = plant.step(SteerCommand(drive_torque_nm=torques), 50)
        accel = (s2.forward_speed_mps - s1.forward_speed_mps) / 0.05
        assert accel == pytest.approx(expected, rel=2e-3)
        s3 = plant.step(SteerCommand(speed_mps=1.0), 50)
        assert s3.forward_speed_mps < s2.forward_speed_mps  # the speed loop took over


def test_a_signal_buffer_with_too_few_rows_is_refused_before_anything_is_written():
    from concic.core.errors import InputError

    plant = make_plant("nonlinear3", PRESETS["concic3"], DT)
    s0 = plant.reset(Pose2D(), 1.0)
    out = np.zeros((3, len(signal_names(plant.wheel_names))))
    with pytest.raises(InputError) as err:
        plant.step(SteerCommand(speed_mps=1.0), 5, out)
    assert err.value.field == "out"
    assert not out.any() and plant.time_s == s0.time_s


@pytest.mark.parametrize("kind", ["nonlinear3", "kinematic", "linear3", "nonlinear4w"])
def test_a_copied_plant_continues_exactly_as_the_original(kind):
    """The compiled plants keep command, parameters and state as views of one kernel buffer:
    a copy (deepcopy, pickle) must not break that aliasing."""
    import copy
    import pickle

    v = PRESETS["concic3"]
    fresh = make_plant(kind, v, DT)
    plant = copy.deepcopy(fresh)  # before reset: no kernel buffer yet
    plant.reset(Pose2D(), 1.0)
    plant.step(SteerCommand(0.05, speed_mps=1.2), 20)
    twins = [plant, copy.deepcopy(plant), pickle.loads(pickle.dumps(plant))]
    finals = []
    for p in twins:
        p.set_disturbance(5.0, 1.0)
        for k in range(5):
            s = p.step(SteerCommand(0.05 - 0.01 * k, speed_mps=1.2), 10)
        finals.append(s)
    assert finals[0].yaw_rate_radps != 0.0
    assert finals[1] == finals[0] and finals[2] == finals[0]
