"""The path-tracking error model (7.19)-(7.25), its slow/fast split (7.31)-(7.33)
and its steady state on a curve, each against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from concic.core.types import Pose2D
from concic.dynamics.tracking import (
    SLOW_STATES,
    kinematic_slow_subsystem,
    slow_fast_split,
    steady_state,
    tracking_model,
)
from concic.paths.shapes import circle, straight
from concic.vehicles import PRESETS

VEHICLE = PRESETS["concic3"]


def _bicycle_world(t, x, speed, steer, veh):
    """Linear 2-DOF bicycle written out from equations.md, with the pose integrated
    in the world frame (exact trigonometry): x = [X, Y, psi, V_w, Omega]."""
    _, _, psi, vw, om = x
    a, b, m, iz = veh.cg_to_front_m, veh.cg_to_rear_m, veh.mass_kg, veh.yaw_inertia_kgm2
    cf, cr = veh.cornering_stiffness_front_n_per_rad, veh.cornering_stiffness_rear_n_per_rad
    f_f = cf * (steer(t) - (vw + a * om) / speed)
    f_r = cr * (0.0 - (vw - b * om) / speed)
    return [
        speed * math.cos(psi) - vw * math.sin(psi),
        speed * math.sin(psi) + vw * math.cos(psi),
        om,
        (f_f + f_r) / m - speed * om,
        (a * f_f - b * f_r) / iz,
    ]


def _model_against_world(path, kappa, eps, speed=1.0):
    """Max |difference| in (e_d, e_theta) between the error model and the world-frame
    bicycle projected on ``path``, from errors ``eps`` about the curve's steady state
    with a steer excitation of amplitude 2 eps, over 4 s."""
    model = tracking_model(VEHICLE, speed)
    x_ss, u_ss = steady_state(model, kappa)

    def steer(t):
        return float(u_ss[0]) + 2.0 * eps * math.sin(2.0 * t)

    pose = path.offset_pose(0.0, eps, eps)
    # both models start at the curve's steady sideslip (e_theta_ss = -V_w / V)
    x0_world = [pose.x_m, pose.y_m, pose.yaw_rad + x_ss[3], x_ss[1], x_ss[2]]
    x0_err = np.array([eps, x_ss[1], x_ss[2], eps + x_ss[3]])
    t_eval = np.linspace(0.0, 4.0, 81)
    tol = {"t_eval": t_eval, "rtol": 1e-10, "atol": 1e-12}
    world = solve_ivp(_bicycle_world, (0, 4.0), x0_world, args=(speed, steer, VEHICLE), **tol)
    lin = solve_ivp(
        lambda t, x: model.a @ x + model.b[:, 0] * steer(t) + model.e * kappa,
        (0, 4.0),
        x0_err,
        **tol,
    )
    assert np.allclose(world.y[3:], lin.y[1:3], atol=1e-9)  # the lateral model is shared
    s_hint, d_off, d_head = 0.0, 0.0, 0.0
    for k in range(len(t_eval)):
        err = path.errors(Pose2D(*world.y[:3, k]), s_hint)
        s_hint = err.s_m
        d_off = max(d_off, abs(err.offset_m - lin.y[0, k]))
        d_head = max(d_head, abs(err.heading_error_rad - lin.y[3, k]))
    return d_off, d_head, np.abs(lin.y[0]).max()


def test_error_model_reproduces_bicycle_on_a_straight_path():
    """(7.19)-(7.21) linearise sin e_theta only: the mismatch is third order in the errors."""
    d_off, d_head, excursion = _model_against_world(straight(20.0), 0.0, 0.02)
    assert excursion > 0.1  # a real excursion, not a trivially small one
    assert d_head < 1e-10  # e_theta' = Omega exactly on a straight path
    assert d_off < 1e-3 * excursion
    d_off_half, _, _ = _model_against_world(straight(20.0), 0.0, 0.01)
    assert d_off_half < d_off / 6.0  # ~1/8 for a cubic remainder


def test_error_model_is_first_order_exact_in_curvature():
    """On a circle the model (e_theta' = Omega - V kappa) neglects terms of order kappa^2:
    halving kappa must cut the mismatch about fourfold (a first-order error, e.g. a
    wrong sign on the curvature input, would only halve it)."""
    worse = _model_against_world(circle(10.0), 0.1, 0.01)
    better = _model_against_world(circle(20.0), 0.05, 0.01)
    assert better[0] < 0.3 * worse[0]
    assert better[1] < 0.3 * worse[1]
    assert better[0] < 0.01 * better[2]


@pytest.mark.parametrize(
    ("double_steer", "lag"), [(False, None), (True, None), (False, 0.1), (True, 0.3)]
)
@pytest.mark.parametrize("speed", [0.3, 1.0, 2.0])
def test_modal_split_keeps_the_spectrum(double_steer, lag, speed):
    model = tracking_model(VEHICLE, speed, double_steer=double_steer, steer_lag_s=lag)
    split = slow_fast_split(model.a, model.b)
    full = np.sort_complex(np.linalg.eigvals(model.a))
    parts = np.sort_complex(
        np.concatenate([np.linalg.eigvals(split.a_slow), split.fast_eigenvalues])
    )
    assert np.allclose(parts, full, atol=1e-8 * np.abs(full).max())
    # fast poles of the 2-DOF part: roots of the characteristic polynomial (5.16)
    a, b, m, iz = (VEHICLE.cg_to_front_m, VEHICLE.cg_to_rear_m, VEHICLE.mass_kg,
                   VEHICLE.yaw_inertia_kgm2)  # fmt: skip
    cf, cr = VEHICLE.cornering_stiffness_front_n_per_rad, VEHICLE.cornering_stiffness_rear_n_per_rad
    poly = [
        m * iz * speed**2,
        iz * speed * (cf + cr) + m * speed * (a * a * cf + b * b * cr),
        cf * cr * (a + b) ** 2 + m * speed**2 * (b * cr - a * cf),
    ]
    roots = np.sort_complex(np.roots(poly))
    fast = np.sort_complex(split.fast_eigenvalues)
    for r in roots:
        assert np.min(np.abs(fast - r)) < 1e-8 * abs(r)
    # the transformation block-diagonalises A and carries B along
    n = model.a.shape[0]
    fast_idx = list(split.fast_index)
    t = np.vstack([split.slow_rows, np.eye(n)[fast_idx]])
    a_t = t @ model.a @ np.linalg.inv(t)
    assert np.allclose(a_t[:2, :2], [[0.0, speed], [0.0, 0.0]], atol=1e-9)
    assert np.allclose(a_t[:2, 2:], 0.0, atol=1e-9 * np.abs(model.a).max())
    assert np.allclose(a_t[2:, :2], 0.0)
    assert np.allclose((t @ model.b)[:2], split.b_slow)


def test_slow_input_matrix_tends_to_kinematic_limit():
    """As C -> infinity the slow subsystem becomes the kinematic bicycle at the CG:
    e_d' = V e_theta + (b V / L) delta, e_theta' = (V / L) delta (4.50)."""
    stiff = VEHICLE.replace(
        cornering_stiffness_front_n_per_rad=3.5e8, cornering_stiffness_rear_n_per_rad=3.5e8
    )
    speed, wb, b = 1.5, VEHICLE.wheelbase_m, VEHICLE.cg_to_rear_m
    split = slow_fast_split(*_ab(tracking_model(stiff, speed)))
    assert split.b_slow[:, 0] == pytest.approx([b * speed / wb, speed / wb], rel=1e-5)
    # the rear-axle point has no lateral velocity: shifting e_d by -b e_theta
    # turns it into kinematic_slow_subsystem exactly
    a_k, b_k = kinematic_slow_subsystem(wb, speed)
    shift = np.array([[1.0, -b], [0.0, 1.0]])
    assert np.allclose(shift @ split.a_slow @ np.linalg.inv(shift), a_k)
    assert np.allclose(shift @ split.b_slow, b_k, atol=1e-5)


def _ab(model):
    return model.a, model.b


def test_split_refuses_a_model_without_the_tracking_structure():
    a = np.diag([-1.0, -2.0, -3.0, -4.0])
    a[1, 0] = 1.0  # a fast state driven by e_d
    with pytest.raises(ValueError, match="fast states depend"):
        slow_fast_split(a, np.ones((4, 1)), SLOW_STATES)


@pytest.mark.parametrize("speed", [0.5, 1.0, 2.0])
@pytest.mark.parametrize("kappa", [1.0 / 3.0, -0.5])
def test_steady_state_on_a_curve_front_steer(speed, kappa):
    """Front steer: delta = L kappa (1 + A_s V^2) (the understeer term), Omega = V kappa,
    and the CG velocity points along the path: e_theta = -V_w / V."""
    model = tracking_model(VEHICLE, speed)
    x, u = steady_state(model, kappa)
    a_s = VEHICLE.stability_factor_s2_per_m2
    assert u[0] == pytest.approx(VEHICLE.wheelbase_m * kappa * (1.0 + a_s * speed**2), rel=1e-12)
    assert x[2] == pytest.approx(speed * kappa, rel=1e-12)
    assert x[0] == pytest.approx(0.0, abs=1e-14)
    assert x[3] == pytest.approx(-x[1] / speed, rel=1e-12)
    # rear slip (4.40) carries the centripetal force share a/L of M V^2 kappa
    b_r = -(x[1] - VEHICLE.cg_to_rear_m * x[2]) / speed
    share = VEHICLE.cg_to_front_m / VEHICLE.wheelbase_m
    f_r = VEHICLE.cornering_stiffness_rear_n_per_rad * b_r
    assert f_r == pytest.approx(share * VEHICLE.mass_kg * speed**2 * kappa, rel=1e-12)
    assert np.allclose(model.a @ x + model.b @ u + model.e * kappa, 0.0, atol=1e-12)


@pytest.mark.parametrize("lag", [None, 0.1])
def test_steady_state_on_a_curve_double_steer(lag):
    """Double steer, no heading error: V_w = 0, axle forces split M V^2 kappa by b/L and a/L,
    so delta_f = a kappa + F_f / C_f and delta_r = -b kappa + F_r / C_r."""
    speed, kappa = 1.2, 0.4
    model = tracking_model(VEHICLE, speed, double_steer=True, steer_lag_s=lag)
    x, u = steady_state(model, kappa)
    a, b, wb = VEHICLE.cg_to_front_m, VEHICLE.cg_to_rear_m, VEHICLE.wheelbase_m
    centripetal = VEHICLE.mass_kg * speed**2 * kappa
    d_f = a * kappa + centripetal * b / wb / VEHICLE.cornering_stiffness_front_n_per_rad
    d_r = -b * kappa + centripetal * a / wb / VEHICLE.cornering_stiffness_rear_n_per_rad
    assert u == pytest.approx([d_f, d_r], rel=1e-12)
    assert x[:4] == pytest.approx([0.0, 0.0, speed * kappa, 0.0], abs=1e-12)
    if lag:
        assert x[4:] == pytest.approx(u, rel=1e-12)  # the lagged angles settle on the commands
