"""The tyre laws of concic.dynamics.tyres against closed forms and their defining properties.

Closed forms are written out here independently of the module: Fiala's polynomial in
tan(beta) (expanded, not in the module's z form), the magic formula with B from the
slope condition, and numerical derivatives (central differences) for the slopes.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from concic.core.errors import InputError
from concic.dynamics import tyres as tl
from concic.vehicles import PRESETS, resolve_vehicle

C = 41_500.0  # N/rad, a car wheel
N = 4360.0  # N
MU = 0.8
BETAS = np.radians(np.linspace(-25.0, 25.0, 201))


def _fiala_closed_form(beta: float, c: float, mu: float, n: float) -> float:
    t = math.tan(beta)
    if abs(t) >= 3.0 * mu * n / c:
        return math.copysign(mu * n, beta)
    return c * t - c**2 * abs(t) * t / (3 * mu * n) + c**3 * t**3 / (27 * mu**2 * n**2)


def test_fiala_equals_its_closed_form():
    for beta in BETAS:
        assert tl.fiala_lateral_force(beta, C, MU * N) == pytest.approx(
            _fiala_closed_form(beta, C, MU, N), rel=1e-12, abs=1e-9
        )


def test_fiala_slope_at_zero_is_the_cornering_stiffness_and_peak_is_mu_n():
    h = 1e-7
    slope = (tl.fiala_lateral_force(h, C, MU * N) - tl.fiala_lateral_force(-h, C, MU * N)) / (2 * h)
    assert slope == pytest.approx(C, rel=1e-6)
    forces = np.array([tl.fiala_lateral_force(b, C, MU * N) for b in BETAS])
    assert np.max(np.abs(forces)) == pytest.approx(MU * N, rel=1e-12)
    assert np.all(np.abs(forces) <= MU * N * (1 + 1e-12))
    # full sliding from tan(beta) = 3 mu N / C on, and odd in beta
    beta_sl = math.atan(3 * MU * N / C)
    assert tl.fiala_lateral_force(beta_sl * 1.001, C, MU * N) == MU * N
    assert tl.fiala_lateral_force(beta_sl * 0.9, C, MU * N) < MU * N
    np.testing.assert_allclose(forces, -forces[::-1], atol=1e-9)


def _pacejka_closed_form(beta, c, d, s, e):
    b = c / (s * d)
    x = b * beta
    return d * math.sin(s * math.atan(x - e * (x - math.atan(x))))


@pytest.mark.parametrize("shape,curvature", [(1.3, -0.5), (1.6, 0.3), (1.0, 0.0)])
def test_pacejka_equals_its_closed_form_with_slope_c_and_peak_d(shape, curvature):
    d = MU * N
    for beta in BETAS:
        assert tl.pacejka_lateral_force(beta, C, d, shape, curvature) == pytest.approx(
            _pacejka_closed_form(beta, C, d, shape, curvature), rel=1e-12, abs=1e-9
        )
    h = 1e-7
    slope = (
        tl.pacejka_lateral_force(h, C, d, shape, curvature)
        - tl.pacejka_lateral_force(-h, C, d, shape, curvature)
    ) / (2 * h)
    assert slope == pytest.approx(C, rel=1e-6)
    fine = np.radians(np.linspace(0.0, 89.0, 20001))
    peak = max(tl.pacejka_lateral_force(b, C, d, shape, curvature) for b in fine)
    if shape > 1.0:
        assert peak == pytest.approx(d, rel=1e-6)  # sin reaches 1 where S atan(.) = pi/2
    assert peak <= d * (1 + 1e-12)


@pytest.mark.parametrize("p_exp,q_exp", [(0.9, 0.8), (0.7, 0.5), (1.0, 1.0)])
def test_pacejka_load_sensitivity_of_peak_and_stiffness(p_exp, q_exp):
    n0 = N
    for ratio in (0.25, 0.5, 1.0, 1.7, 2.0, 3.0):
        load = ratio * n0
        c, peak = tl.load_scaled(tl.PACEJKA, C, MU, load, n0, p_exp, q_exp)
        assert peak == pytest.approx(MU * n0 * ratio**p_exp, rel=1e-12)
        assert c == pytest.approx(C * ratio**q_exp, rel=1e-12)
        # the whole curve: slope C (N/N0)^q at zero slip, peak mu N0 (N/N0)^p
        h = 1e-7
        slope = (
            tl.lateral_force(tl.PACEJKA, h, C, MU, load, n0, 1.3, -0.5, p_exp, q_exp)[0]
            - tl.lateral_force(tl.PACEJKA, -h, C, MU, load, n0, 1.3, -0.5, p_exp, q_exp)[0]
        ) / (2 * h)
        assert slope == pytest.approx(C * ratio**q_exp, rel=1e-6)
    # less than proportional (thesis 4.1-4.2): doubling the load less than doubles the peak
    if p_exp < 1.0:
        lo = tl.load_scaled(tl.PACEJKA, C, MU, n0, n0, p_exp, q_exp)[1]
        hi = tl.load_scaled(tl.PACEJKA, C, MU, 2 * n0, n0, p_exp, q_exp)[1]
        assert hi / lo == pytest.approx(2.0**p_exp) and hi / lo < 2.0


def test_fiala_peak_is_mu_n_at_any_load_and_stiffness_scales_with_q():
    for ratio in (0.3, 1.0, 2.2):
        load = ratio * N
        c, peak = tl.load_scaled(tl.FIALA, C, MU, load, N, 0.9, 0.8)
        assert peak == pytest.approx(MU * load)
        assert c == pytest.approx(C * ratio**0.8)
        big = tl.lateral_force(tl.FIALA, math.radians(60), C, MU, load, N, 1.3, 0.0, 0.9, 0.8)[0]
        assert big == pytest.approx(MU * load)


def test_linear_law_is_c_beta_whatever_the_load():
    for load in (10.0, N, 5 * N):
        f, _ = tl.lateral_force(tl.LINEAR, 0.2, C, MU, load, N, 1.3, 0.0, 0.9, 0.8)
        assert f == pytest.approx(C * 0.2)


def test_combined_slip_never_leaves_the_ellipse():
    rng = np.random.default_rng(5)
    for _ in range(5000):
        fy_max = rng.uniform(1.0, 8000.0)
        fx_max = fy_max * rng.uniform(0.2, 3.0)
        fx = rng.normal(0.0, 2.0) * fx_max
        fy = rng.normal(0.0, 1.0) * fy_max
        gx, gy = tl.friction_ellipse(fx, fy, fx_max, fy_max)
        assert (gx / fx_max) ** 2 + (gy / fy_max) ** 2 <= 1.0 + 1e-12
        inside = (fx / fx_max) ** 2 + (fy / fy_max) ** 2 <= 1.0
        if inside:  # untouched inside
            assert (gx, gy) == (fx, fy)
        else:  # signs kept, magnitudes only reduced
            assert gx * fx >= 0 and gy * fy >= 0 and abs(gx) <= abs(fx) and abs(gy) <= abs(fy)
    assert tl.friction_ellipse(100.0, 5.0, 0.0, 0.0) == (0.0, 0.0)  # a wheel in the air


def test_shipped_thesis_car_has_thesis_cornering_coefficients_and_a_4_degree_knee():
    from concic.core.resources import models_dir

    v = resolve_vehicle(str(models_dir() / "car" / "vehicles" / "car_thesis.toml"))
    n_f = v.weight_n * v.cg_to_rear_m / v.wheelbase_m
    n_r = v.weight_n * v.cg_to_front_m / v.wheelbase_m
    k_f = v.cornering_stiffness_front_n_per_rad / n_f
    k_r = v.cornering_stiffness_rear_n_per_rad / n_r
    assert 5.7 <= k_f <= 11.5 and 5.7 <= k_r <= 11.5  # thesis 5.4, fig 5.9
    assert v.steer_class == "understeer" and v.tyre_model == "linear"
    mu = v.tyre_friction_coefficient
    knees = [math.degrees(tl.knee_slip_rad(k * n, mu, n)) for k, n in ((k_f, n_f), (k_r, n_r))]
    assert all(3.5 <= k <= 5.0 for k in knees), knees  # "linear up to about 4 degrees"
    # and the presets the tests pin keep the thesis's linear tyres
    assert all(p.tyre_model == "linear" for p in PRESETS.values())


@pytest.mark.parametrize(
    "field,value",
    [
        ("tyre_model", "magic"),
        ("tyre_model", 3),
        ("tyre_pacejka_shape", 2.5),
        ("tyre_pacejka_curvature", 1.0),
        ("tyre_peak_load_exponent", 0.0),
        ("tyre_stiffness_load_exponent", 1.5),
        ("tyre_longitudinal_peak_ratio", -1.0),
        ("front_roll_stiffness_share", 1.0),
    ],
)
def test_bad_tyre_fields_are_refused_naming_the_field(field, value):
    with pytest.raises(InputError, match=field):
        resolve_vehicle("car_us", {field: value})
