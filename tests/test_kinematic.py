"""Kinematic models against turning-circle geometry and the no-slip constraints."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from concic.core.units import GRAVITY_MPS2
from concic.dynamics import kinematic as kin
from concic.dynamics.constraints import lateral_residuals, wheel_lateral_residuals
from concic.vehicles import PRESETS


def _run(f, params, x0, u, t_end, n=201):
    ts = np.linspace(0, t_end, n)
    sol = solve_ivp(
        lambda t, x: f(t, x, u, params), (0, t_end), x0, t_eval=ts, rtol=1e-10, atol=1e-12
    )
    return sol.y


def _circle_fit(x, y):
    """Centre and radius of the least-squares circle through the points."""
    a = np.column_stack([2 * x, 2 * y, np.ones_like(x)])
    cx, cy, c = np.linalg.lstsq(a, x * x + y * y, rcond=None)[0]
    return cx, cy, math.sqrt(c + cx * cx + cy * cy)


def test_body_velocities_satisfy_the_constraints():
    v = PRESETS["concic3"]
    rng = np.random.default_rng(11)
    for _ in range(20):
        speed = rng.uniform(0.1, 3.0)
        d_f, d_r = rng.uniform(-0.7, 0.7, 2)
        vw, om = kin.body_velocities(v, speed, d_f, d_r)
        assert_allclose(lateral_residuals(v, speed, vw, om, d_f, d_r), 0.0, atol=1e-12)


def test_front_steer_turning_circle():
    """Fixed rear axle: the CG runs on radius sqrt(b^2 + (L / tan delta)^2)."""
    v = PRESETS["tricycle"].replace(rolling_resistance=0.0)
    p = kin.KinematicParams(v)
    delta, speed = 0.3, 1.0
    xs = _run(kin.kinematic_bicycle, p, [0, 0, 0, speed], [delta, 0.4, 0.0], 10.0)
    assert_allclose(xs[3], speed)  # rear steer input ignored, no drag: speed constant
    _, _, radius = _circle_fit(xs[0], xs[1])
    expected = math.hypot(v.cg_to_rear_m, v.wheelbase_m / math.tan(delta))
    assert radius == pytest.approx(expected, rel=1e-6)
    # All three wheels of the tricycle roll without side slip on that motion.
    vw, om = kin.body_velocities(v, speed, delta, 0.0)
    steer = [delta if w.steered else 0.0 for w in v.wheels()]
    assert_allclose(wheel_lateral_residuals(v, speed, vw, om, steer), 0.0, atol=1e-12)


def test_counter_phase_double_steer():
    """delta_r = -delta_f: Omega = 2 V tan(delta) / L, the centre at x = (a - b) / 2."""
    v = PRESETS["concic3"].replace(rolling_resistance=0.0)
    p = kin.KinematicParams(v)
    delta, speed = 0.2, 0.8
    _vw, om = kin.body_velocities(v, speed, delta, -delta)
    assert om == pytest.approx(2 * speed * math.tan(delta) / v.wheelbase_m)
    xs = _run(kin.kinematic_double_steer, p, [0, 0, 0, speed], [delta, -delta, 0.0], 8.0)
    _, _, radius = _circle_fit(xs[0], xs[1])
    offset = 0.5 * (v.cg_to_front_m - v.cg_to_rear_m)
    expected = math.hypot(v.wheelbase_m / (2 * math.tan(delta)), offset)
    assert radius == pytest.approx(expected, rel=1e-6)


def test_in_phase_double_steer_crabs():
    v = PRESETS["concic3"].replace(rolling_resistance=0.0)
    p = kin.KinematicParams(v)
    delta = 0.25
    xs = _run(kin.kinematic_double_steer, p, [0, 0, 0, 1.0], [delta, delta, 0.0], 3.0)
    assert_allclose(xs[2], 0.0, atol=1e-12)  # heading unchanged
    assert xs[1, -1] / xs[0, -1] == pytest.approx(math.tan(delta), rel=1e-8)


def test_rolling_resistance_decelerates_at_fr_g():
    v = PRESETS["concic3"]
    p = kin.KinematicParams(v)
    xs = _run(kin.kinematic_double_steer, p, [0, 0, 0, 1.0], [0.0, 0.0, 0.0], 2.0)
    assert xs[3, -1] == pytest.approx(1.0 - v.rolling_resistance * GRAVITY_MPS2 * 2.0, rel=1e-6)


def test_steer_lag_reaches_command():
    v = PRESETS["concic3"]
    p = kin.KinematicParams(v, steer_lag_s=0.1)
    assert kin.kinematic_state_names(p)[-2:] == ("front_steer_rad", "rear_steer_rad")
    xs = _run(kin.kinematic_double_steer, p, [0, 0, 0, 1.0, 0, 0], [0.2, -0.1, 0.0], 0.3)
    assert xs[4, -1] == pytest.approx(0.2 * (1 - math.exp(-3.0)), rel=1e-6)
    assert xs[5, -1] == pytest.approx(-0.1 * (1 - math.exp(-3.0)), rel=1e-6)


def test_diffdrive_turning_radius_and_spin_in_place():
    """R = d (w_R + w_L) / (w_R - w_L); equal and opposite wheel speeds spin in place."""
    v = PRESETS["diffdrive"]
    p = kin.KinematicParams(v)
    w_l, w_r = 10.0, 14.0
    xs = _run(kin.diffdrive, p, [0, 0, 0], [w_l, w_r], 6.0)
    _cx, cy, radius = _circle_fit(xs[0], xs[1])
    d = v.half_track_m
    assert radius == pytest.approx(d * (w_r + w_l) / (w_r - w_l), rel=1e-6)
    assert cy > 0  # right wheel faster: turning left, centre on the left
    spin = _run(kin.diffdrive, p, [1.0, 2.0, 0.0], [-5.0, 5.0], 1.0)
    assert_allclose(spin[0], 1.0, atol=1e-12)
    assert_allclose(spin[1], 2.0, atol=1e-12)
    assert spin[2, -1] == pytest.approx(v.wheel_radius_m * 5.0 / d)
