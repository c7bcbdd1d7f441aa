"""The numba tyre kernel against an independent numpy evaluation and physical bounds."""

from __future__ import annotations

import numpy as np
import pytest

from concic.plants.mujoco import tyres as ty

N_WHEELS = 400


def _tables(rng: np.random.Generator, n: int) -> np.ndarray:
    ftab = np.zeros((n, ty.N_FCOLS))
    ftab[:, ty.F_RADIUS] = rng.uniform(0.04, 0.35, n)
    ftab[:, ty.F_C_LAT] = rng.uniform(100.0, 1e5, n)
    ftab[:, ty.F_C_LONG] = rng.uniform(100.0, 1e5, n)
    ftab[:, ty.F_SPIN_INERTIA] = rng.uniform(5e-4, 2.0, n)
    ftab[:, ty.F_M_LAT] = rng.uniform(1.0, 800.0, n)
    ftab[:, ty.F_LOAD_FLOOR] = rng.uniform(1.0, 50.0, n)
    return ftab


def _states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    v_h = rng.normal(0.0, 2.0, n) * rng.choice([1e-3, 1e-1, 1.0], n)
    v_l = rng.normal(0.0, 0.3, n) * rng.choice([1e-3, 1e-1, 1.0], n)
    spin = rng.normal(0.0, 30.0, n)
    load = np.where(rng.uniform(size=n) < 0.1, 0.0, rng.uniform(0.0, 5000.0, n))
    torque = rng.normal(0.0, 20.0, n)
    return v_h, v_l, spin, load, torque


def _numpy_reference(v_h, v_l, spin, load, torque, ftab, model, f_r, mu, dt):
    """The module docstring's formulas, written again in plain vectorised numpy."""
    r, c, c_x = ftab[:, ty.F_RADIUS], ftab[:, ty.F_C_LAT], ftab[:, ty.F_C_LONG]
    j, m_lat, floor_n = ftab[:, ty.F_SPIN_INERTIA], ftab[:, ty.F_M_LAT], ftab[:, ty.F_LOAD_FLOOR]
    beta = -np.arctan2(v_l, np.maximum(np.abs(v_h), model.slip_speed_floor_mps))
    fy = c * beta
    fy = np.sign(fy) * np.minimum(np.abs(fy), m_lat * np.abs(v_l) / dt)
    k = c_x / np.hypot(v_h, model.longitudinal_slip_speed_mps)
    fx = k * (r * spin - v_h + dt * r * torque / j) / (1.0 + k * dt * r**2 / j)
    contact = np.clip(load / floor_n, 0.0, 1.0)
    fx, fy = fx * contact, fy * contact
    if model.saturate:
        scale = np.minimum(1.0, mu * load / np.maximum(np.hypot(fx, fy), 1e-300))
        fx, fy = fx * scale, fy * scale
    f_roll = -f_r * load * np.tanh(v_h / model.rolling_speed_scale_mps)
    airborne = load <= 0.0
    fx[airborne] = fy[airborne] = f_roll[airborne] = 0.0
    return fx, fy, f_roll, beta


def _kernel(states, ftab, model, f_r=0.015, mu=0.8, dt=0.001):
    out = np.zeros((len(states[0]), 4))
    ty.wheel_forces(*states, ftab, model.scalars(f_r, mu, dt), out)
    return out


@pytest.mark.parametrize("saturate", [False, True])
def test_kernel_matches_independent_numpy_evaluation(saturate):
    rng = np.random.default_rng(20261214)
    model = ty.TyreModel(saturate=saturate)
    ftab = _tables(rng, N_WHEELS)
    states = _states(rng, N_WHEELS)
    out = _kernel(states, ftab, model)
    ref = _numpy_reference(*states, ftab, model, 0.015, 0.8, 0.001)
    for col, expected in enumerate(ref):
        np.testing.assert_allclose(out[:, col], expected, rtol=1e-12, atol=1e-9)


def test_zero_slip_angle_gives_zero_lateral_force():
    rng = np.random.default_rng(1)
    ftab = _tables(rng, N_WHEELS)
    v_h, _, spin, load, torque = _states(rng, N_WHEELS)
    out = _kernel((v_h, np.zeros(N_WHEELS), spin, load, torque), ftab, ty.TyreModel())
    assert np.all(out[:, 1] == 0.0)
    assert np.all(out[:, 3] == 0.0)


def test_slip_angle_is_equations_md_form_when_rolling_forward():
    """beta = delta - atan2(V_w + x Omega, V_u - y Omega), in the wheel frame."""
    rng = np.random.default_rng(2)
    n = 200
    vu, vw, om = rng.uniform(0.3, 3.0, n), rng.normal(0, 0.1, n), rng.normal(0, 0.5, n)
    x, y, delta = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.3, 0.3, n), rng.uniform(-0.5, 0.5, n)
    vx, vy = vu - y * om, vw + x * om  # contact velocity in the body frame
    v_h = vx * np.cos(delta) + vy * np.sin(delta)
    v_l = -vx * np.sin(delta) + vy * np.cos(delta)
    ftab = _tables(rng, n)
    out = _kernel(
        (v_h, v_l, v_h / ftab[:, ty.F_RADIUS], np.full(n, 500.0), np.zeros(n)), ftab, ty.TyreModel()
    )
    expected = delta - np.arctan2(vy, vx)
    np.testing.assert_allclose(out[:, 3], expected, atol=1e-12)


def test_lateral_force_is_linear_in_slip_angle_by_default():
    """F_y = C beta wherever the low-speed cap does not bind (speed above C dt / m_lat)."""
    rng = np.random.default_rng(3)
    n = 200
    ftab = _tables(rng, n)
    v_h = ftab[:, ty.F_C_LAT] * 0.001 / ftab[:, ty.F_M_LAT] * rng.uniform(1.5, 10.0, n) + 0.06
    v_l = v_h * np.tan(rng.uniform(-0.07, 0.07, n))
    load = ftab[:, ty.F_LOAD_FLOOR] * rng.uniform(1.0, 100.0, n)
    out = _kernel((v_h, v_l, v_h / ftab[:, ty.F_RADIUS], load, np.zeros(n)), ftab, ty.TyreModel())
    np.testing.assert_allclose(out[:, 1], ftab[:, ty.F_C_LAT] * out[:, 3], rtol=1e-12)


def test_standstill_is_finite_and_bounded():
    rng = np.random.default_rng(4)
    ftab = _tables(rng, N_WHEELS)
    zeros = np.zeros(N_WHEELS)
    _, _, spin, load, torque = _states(rng, N_WHEELS)
    for v_l in (zeros, np.full(N_WHEELS, 1e-12), rng.normal(0, 1e-3, N_WHEELS)):
        out = _kernel((zeros, v_l, spin, load, torque), ftab, ty.TyreModel())
        assert np.all(np.isfinite(out))
        # lateral: never more than the force that stops the sliding within one step
        assert np.all(np.abs(out[:, 1]) <= ftab[:, ty.F_M_LAT] * np.abs(v_l) / 0.001 + 1e-9)
        assert np.all(np.abs(out[:, 3]) < np.pi / 2)
        # rolling resistance vanishes smoothly with the rolling speed
        assert np.all(out[:, 2] == 0.0)


def test_saturation_bounds_tyre_force_by_mu_n():
    rng = np.random.default_rng(5)
    ftab = _tables(rng, N_WHEELS)
    v_h, v_l, spin, load, torque = _states(rng, N_WHEELS)
    v_l = v_l * 50.0  # large slip angles
    out = _kernel(
        (v_h, v_l, spin * 10, load, torque * 10), ftab, ty.TyreModel(saturate=True), mu=0.8
    )
    assert np.all(np.hypot(out[:, 0], out[:, 1]) <= 0.8 * load * (1 + 1e-12) + 1e-12)
    # and the bound is reached somewhere, so the test can tell a missing cap
    assert np.any(np.hypot(out[:, 0], out[:, 1]) > 0.79 * load)


def test_steady_rolling_gives_thesis_tractive_effort():
    """J omega' = T - r F_x (4.14): in steady rolling F_x = T / r, at slip s = T / (r k)."""
    rng = np.random.default_rng(6)
    n = 100
    ftab = _tables(rng, n)
    v_h = rng.uniform(0.0, 3.0, n)
    torque = rng.normal(0, 10.0, n)
    r = ftab[:, ty.F_RADIUS]
    k = ftab[:, ty.F_C_LONG] / np.hypot(v_h, ty.TyreModel().longitudinal_slip_speed_mps)
    spin = (v_h + torque / (r * k)) / r
    load = ftab[:, ty.F_LOAD_FLOOR] * 10.0
    out = _kernel((v_h, np.zeros(n), spin, load, torque), ftab, ty.TyreModel())
    np.testing.assert_allclose(out[:, 0], torque / r, rtol=1e-9, atol=1e-9)


def test_airborne_wheel_carries_nothing():
    rng = np.random.default_rng(7)
    ftab = _tables(rng, N_WHEELS)
    v_h, v_l, spin, _, torque = _states(rng, N_WHEELS)
    out = _kernel((v_h, v_l, spin, np.zeros(N_WHEELS), torque), ftab, ty.TyreModel())
    assert np.all(out[:, :3] == 0.0)
