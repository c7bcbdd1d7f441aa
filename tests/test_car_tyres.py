"""The car on MuJoCo with saturating tyres, against the analytical models and mu g.

The shipped thesis-range car (models/car/vehicles/car_thesis_fiala.toml: cornering
coefficients 9.5 / 11 N/N/rad, Fiala tyres, mu = 0.8) is driven open loop through
``concic.analysis.compare``, MuJoCo being the sim. Bounds are issue 15's: steady yaw rate
within 3 % and transients within 10 % RMS over peak past the tyres' knee; the lateral
acceleration of a ramp steer plateaus at mu g while linear2 keeps rising, and linear2's
error crosses the compare tolerance between 0.25 and 0.4 g (the thesis's 0.3 g).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from concic.analysis import compare as cmp
from concic.core.resources import models_dir
from concic.core.units import GRAVITY_MPS2
from concic.dynamics import tyres as tl
from concic.vehicles import load_vehicle_file

CAR_FILES = models_dir() / "car" / "vehicles"


def _car(model: str):
    suffix = "" if model == "linear" else f"_{model}"
    return load_vehicle_file(CAR_FILES / f"car_thesis{suffix}.toml")


@pytest.fixture(scope="module", params=["fiala", "pacejka"])
def step_past_knee(request):
    v = _car(request.param)
    m = cmp.make_manoeuvre(v, "step", 15.0, "front", math.radians(6.0))
    return v, cmp.compare(v, m, "mujoco", ["nonlinear4w", "linear2"])


def test_step_steer_past_the_knee_mujoco_matches_nonlinear4w(step_past_knee):
    v, c = step_past_knee
    sim = c.sim.signals
    # past the knee: the front tyres' steady slip exceeds atan(mu N / C)
    n_f = v.weight_n * v.cg_to_rear_m / v.wheelbase_m
    knee = tl.knee_slip_rad(v.cornering_stiffness_front_n_per_rad, v.tyre_friction_coefficient, n_f)
    steady = c.sim.time_s >= c.manoeuvre.steady_from_s
    v_u, v_w, om = (
        sim[k][steady].mean() for k in ("forward_speed_mps", "lateral_speed_mps", "yaw_rate_radps")
    )
    front_slip = c.manoeuvre.amplitude_rad - math.atan2(v_w + v.cg_to_front_m * om, v_u)
    assert front_slip > 1.2 * knee
    res = c.results["nonlinear4w"].outputs
    assert abs(res["yaw_rate_radps"]["steady_rel_err"]) <= 0.03
    for out in ("yaw_rate_radps", "lateral_speed_mps", "roll_rad"):
        assert res[out]["rms_over_peak"] <= 0.10, out
    # and the linear model, blind to saturation, is far off (more than 15 % on yaw)
    assert c.results["linear2"].outputs["yaw_rate_radps"]["steady_rel_err"] > 0.15


@pytest.fixture(scope="module")
def ramp():
    v = _car("fiala")
    m = cmp.make_manoeuvre(v, "ramp", 15.0, "front", math.radians(12.0), duration_s=7.5)
    return v, cmp.compare(v, m, "mujoco", ["nonlinear4w", "linear2"])


def test_ramp_steer_lateral_acceleration_plateaus_at_mu_g_while_linear2_keeps_rising(ramp):
    v, c = ramp
    mu_g = v.tyre_friction_coefficient * GRAVITY_MPS2
    t = c.sim.time_s
    late = t >= 0.8 * t[-1]
    nl4w = c.traces["nonlinear4w"].signals["lateral_accel_mps2"]
    assert np.max(np.abs(nl4w)) == pytest.approx(mu_g, rel=0.02)
    assert np.all(np.abs(nl4w[late]) >= 0.95 * mu_g)  # a plateau, not a passing peak
    a_sim = c.sim.signals["lateral_accel_mps2"]
    # MuJoCo: bounded by mu g, saturating below it (README: wheel-spin squat, not modelled
    # by nonlinear4w, takes load off the front axle at the limit)
    assert np.max(np.abs(a_sim)) <= 1.01 * mu_g
    assert np.max(np.abs(a_sim)) >= 0.92 * mu_g
    lin = c.traces["linear2"].signals["lateral_accel_mps2"]
    assert lin[-1] > 1.4 * mu_g and np.all(np.diff(lin[t > 1.0]) > 0)


def test_linear2_departs_from_the_sim_between_a_quarter_and_0_4_g(ramp):
    _, c = ramp
    tol = c.tolerance.rms_over_peak
    a_lin = cmp.departure_accel_mps2(c.sim, c.traces["linear2"], tol)
    assert a_lin is not None and 0.25 <= a_lin / GRAVITY_MPS2 <= 0.40
    # nonlinear4w, with the same tyre law, stays within the tolerance to the limit
    assert cmp.departure_accel_mps2(c.sim, c.traces["nonlinear4w"], tol) is None


@pytest.mark.parametrize("model", ["linear", "fiala"])
def test_double_lane_change_at_speed_with_each_tyre_model(model):
    """25 m/s, the default ISO-proportioned lane change: nonlinear4w follows MuJoCo with
    either tyre law; linear2 does too with linear tyres (the validation setting) and fails
    with saturating ones. (pacejka: README; linear2 is borderline there, 7 % RMS.)"""
    v = _car(model)
    m = cmp.make_manoeuvre(v, "double_lane_change", 25.0, "front")
    c = cmp.compare(v, m, "mujoco", ["nonlinear4w", "linear2"])
    assert c.results["nonlinear4w"].adequate
    assert c.results["linear2"].adequate == (model == "linear")


def test_cli_ramp_reports_where_each_model_departs(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # the default output folder, runs/compare/...
    from concic.cli import main

    car = str(CAR_FILES / "car_thesis_fiala.toml")
    args = ["compare", "--vehicle", car, "--manoeuvre", "ramp", "--speed", "15"]
    rc = main([*args, "--sim", "nonlinear3", "--models", "linear2", "--duration", "4"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "ramp: sim peak lateral acceleration" in out and "tyre model fiala" in out
    assert "linear2      lateral acceleration departs by > 10 % at" in out
    rc = main([*args, "--sim", "nonlinear3", "--frequency", "1"])
    err = capsys.readouterr().err
    assert rc == 2 and "sine and double_lane_change only" in err and err.count("\n") == 1
