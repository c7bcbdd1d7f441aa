"""Model-vs-sim comparison (``concic compare``): pipeline, physics of the errors, CLI.

Reference numbers come from python-control (DC gain, frequency response), a
second integrator (the linear plants' ``solve_ivp`` against the comparison's
exact zero-order-hold discretisation), closed-form scaling laws of the
linearisation error, and the kinematic model.
"""

from __future__ import annotations

import dataclasses
import json
import math

import control
import numpy as np
import pytest

from concic.analysis import compare as cmp
from concic.cli import main
from concic.core.units import GRAVITY_MPS2
from concic.dynamics import linear as lin
from concic.plants import make_plant
from concic.vehicles import PRESETS

CONCIC3 = PRESETS["concic3"]
DT = 0.01
LATERAL = ("lateral_speed_mps", "yaw_rate_radps", "roll_rad")


def _step(v, mode="front", deg=2.0, duration=2.5):
    return cmp.make_manoeuvre(
        v, "step", steer_mode=mode, amplitude_rad=math.radians(deg), duration_s=duration
    )


# --- the pipeline ------------------------------------------------------------------


@pytest.mark.parametrize("sim_physics_dt", [DT, 0.001])
def test_model_against_itself_gives_zero_error(sim_physics_dt):
    """Same model as sim and as model: zero error, exactly when both step at the same
    physics dt; to round-off when the sim steps at 1 ms (its solver's end points then
    differ in the last bits: 10 x 0.001 is not 0.01 in floating point)."""
    m = cmp.make_manoeuvre(CONCIC3, "sine", steer_mode="counter", frequency_hz=1.0, duration_s=3)
    c = cmp.compare(
        CONCIC3, m, sim_kind="nonlinear3", models=("nonlinear3",), sim_physics_dt_s=sim_physics_dt
    )
    res = c.results["nonlinear3"]
    exact = sim_physics_dt == DT
    for name in cmp.OUTPUTS:
        per = res.outputs[name]
        peak = np.max(np.abs(c.sim.signals[name]))
        bound = 0.0 if exact else 1e-12 * peak
        assert per["rms_error"] <= bound and per["peak_error"] <= bound, name
        assert per["correlation"] == pytest.approx(1.0, abs=1e-12), name
        assert abs(per["steady_rel_err"]) <= (0.0 if exact else 1e-9), name
    assert res.path["peak_position_error_m"] <= (0.0 if exact else 1e-12)
    assert res.adequate


@pytest.mark.parametrize("kind", ["linear3", "linear2"])
def test_linear_runner_agrees_with_linear_plant(kind):
    """Two integrators of one model: exact ZOH (compare) and solve_ivp (the plant).

    Both see command k on [t_k, t_(k+1)); a one-sample misalignment of commands
    or samples would differ by about omega * dt = 6 % of the peak at 1 Hz, so
    1e-5 of the peak (the plant's rtol 1e-6 with margin) can only hold if the
    grids line up.
    """
    m = cmp.make_manoeuvre(CONCIC3, "sine", steer_mode="counter", frequency_hz=1.0, duration_s=3)
    mine = cmp.run_linear(CONCIC3, kind, m, DT)
    plant = cmp.run_plant(make_plant(kind, CONCIC3, DT), m, DT, kind)
    np.testing.assert_allclose(mine.time_s, plant.time_s)
    for name in (*cmp.OUTPUTS, "yaw_rad", "front_steer_rad", "rear_steer_rad"):
        peak = np.max(np.abs(plant.signals[name]))
        if peak == 0.0:  # roll of the 2-DOF model
            assert np.all(mine.signals[name] == 0.0)
            continue
        err = np.max(np.abs(mine.signals[name] - plant.signals[name]))
        assert err <= 1e-5 * peak, (name, err, peak)


def test_commands_respect_steer_limit_and_mode():
    v = CONCIC3
    m = cmp.make_manoeuvre(v, "double_lane_change", steer_mode="counter", frequency_hz=1.0)
    assert m.steer_limited  # six body widths of offset in one second needs far more than 45 deg
    u = m.commands(cmp.sample_times(m, DT))
    assert np.max(np.abs(u)) == pytest.approx(v.max_steer_rad)
    np.testing.assert_array_equal(u[:, 0], -u[:, 1])
    sim = cmp.run_model(v, "nonlinear3", m, DT)
    assert np.max(np.abs(sim.signals["front_steer_rad"])) <= v.max_steer_rad + 1e-9


@pytest.mark.parametrize("mode", ["front", "rear", "counter", "both"])
def test_lane_change_reaches_its_offset_kinematically(mode):
    """The amplitude is designed on the linearised kinematic model; the kinematic plant
    (nonlinear trigonometry, steering lag 0.1 s against a 6 s period) must reach the
    offset within 5 % at the end of the straight section and return to within 5 %."""
    m = cmp.make_manoeuvre(CONCIC3, "double_lane_change", steer_mode=mode)
    assert not m.steer_limited
    assert m.lane_offset_m == pytest.approx(2 * CONCIC3.body_width_m)
    k = cmp.run_model(CONCIC3, "kinematic", m, DT)
    period = 1 / m.frequency_hz
    y = k.signals["y_m"]
    i_held = round((m.start_s + 2 * period) / DT)
    assert y[i_held] == pytest.approx(m.lane_offset_m, rel=0.05)
    assert abs(y[-1]) <= 0.05 * m.lane_offset_m


# --- steady states against python-control ------------------------------------------


@pytest.mark.parametrize(
    ("name", "mode"),
    [("concic3", "front"), ("concic3", "rear"), ("concic3", "counter"), ("car_us", "front")],
)
def test_linear2_step_steady_state_equals_dc_gain(name, mode):
    v = PRESETS[name]
    amp = math.radians(1.0)
    m = cmp.make_manoeuvre(v, "step", steer_mode=mode, amplitude_rad=amp)
    tr = cmp.run_linear(v, "linear2", m, DT)
    gain = control.dcgain(lin.linear2_ss(v, m.speed_mps, mode))
    for i, name_out in enumerate(lin.STATES_2DOF):
        got = cmp.steady_value(m, tr.time_s, tr.signals[name_out])
        assert got == pytest.approx(gain[i] * amp, rel=1e-5), name_out


def test_sine_gain_equals_frequency_response():
    """Steady sinusoidal gain = |G(j omega)| of the lagged 3-DOF model (6.24)-(6.30)."""
    v, f, amp = CONCIC3, 1.5, math.radians(1.0)
    m = cmp.make_manoeuvre(v, "sine", steer_mode="front", amplitude_rad=amp, frequency_hz=f)
    tr = cmp.run_linear(v, "linear3", m, DT)
    g = lin.linear6_ss(v, m.speed_mps, "front")(2j * math.pi * f)
    outputs = list(lin.STATES_6DOF)
    for name in ("lateral_speed_mps", "yaw_rate_radps", "roll_rad"):
        # The commands are a zero-order hold of the sine: its fundamental has the
        # amplitude sinc(omega dt / 2) (1 - 3.7e-4 here) and half a sample of delay.
        x = math.pi * f * DT
        expected = abs(complex(np.asarray(g)[outputs.index(name), 0])) * amp * math.sin(x) / x
        assert cmp.steady_value(m, tr.time_s, tr.signals[name]) == pytest.approx(expected, rel=2e-5)


# --- the physics of the model errors -------------------------------------------------


@pytest.mark.parametrize("mode", ["front", "counter", "both"])
def test_linearisation_error_is_second_order_in_steer(mode):
    """linear3 against nonlinear3, steps of 0.5-16 deg, rolling resistance off.

    Without rolling resistance the speed loop needs no steady tractive force,
    and what the linear model drops is trigonometric: 1 - cos delta <= delta^2/2,
    |tan x - x|, |atan x - x| = O(x^3) with slip angles below the steer angle. So
    the relative error must scale as delta^2 (doubling the steer quadruples it:
    ratio within [3.8, 4.4] up to 8 deg), stay below delta^2 (rad), and grow
    monotonically. A pipeline that shifted one trace by a sample would add an
    error linear in delta (ratio 2) and fail.
    """
    v = CONCIC3.replace(rolling_resistance=0.0)
    degs = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0]
    errs = []
    for deg in degs:
        m = _step(v, mode, deg)
        res = cmp.compare_traces(
            v,
            m,
            cmp.run_model(v, "nonlinear3", m, DT),
            cmp.run_linear(v, "linear3", m, DT),
            cmp.Tolerance(),
        )
        errs.append([res.outputs[o]["rms_over_scale"] for o in LATERAL])
    errs = np.array(errs)
    delta = np.radians(degs)[:, None]
    assert np.all(errs <= delta**2)
    assert np.all(np.diff(errs, axis=0) > 0)
    ratios = errs[1:-1] / errs[:-2]
    assert np.all((ratios > 3.8) & (ratios < 4.4)), ratios


def test_rolling_resistance_leaves_a_first_order_residual():
    """With rolling resistance the linear model also drops the lateral component of the
    steered unit's net longitudinal force (F_t - f_r N_f) sin delta. The speed loop shares
    the steady tractive force f_r W equally between the units, so at the front unit it is
    f_r W (1/2 - b/L): relative to the cornering force C_f delta the steady yaw rate is off
    by |f_r W (1/2 - b/L)| / C_f, independent of delta, which dominates at small steer.
    At larger steer the delta^2 term takes over and the error grows monotonically."""
    v = CONCIC3
    expected = abs(v.rolling_resistance * v.weight_n * (0.5 - v.cg_to_rear_m / v.wheelbase_m)) / (
        v.cornering_stiffness_front_n_per_rad
    )
    m = _step(v, "front", 0.1)
    res = cmp.compare_traces(
        v,
        m,
        cmp.run_model(v, "nonlinear3", m, DT),
        cmp.run_linear(v, "linear3", m, DT),
        cmp.Tolerance(),
    )
    got = abs(res.outputs["yaw_rate_radps"]["steady_rel_err"])
    assert got == pytest.approx(expected, rel=0.2)
    errs = []
    for deg in (2.0, 4.0, 8.0, 16.0):
        m = _step(v, "front", deg)
        r = cmp.compare_traces(
            v,
            m,
            cmp.run_model(v, "nonlinear3", m, DT),
            cmp.run_linear(v, "linear3", m, DT),
            cmp.Tolerance(),
        )
        errs.append(r.outputs["yaw_rate_radps"]["rms_over_peak"])
    assert np.all(np.diff(errs) > 0), errs


def test_roll_number_decides_whether_2dof_and_3dof_yaw_rates_coincide():
    """Thesis 5.3: for concic3 (roll number 0.15) the 2-DOF and 3-DOF linear yaw-rate
    responses nearly coincide; for car_us (about 0.55) they do not. Sine steer at
    1.5 Hz, near car_us's roll natural frequency (sqrt((K_phi - M_s g h)/I_x) = 11 rad/s)
    where the roll coupling shows most, and a step."""
    gaps = {}
    for name in ("concic3", "car_us"):
        v = PRESETS[name]
        assert (v.roll_number < 0.2) == (name == "concic3")
        worst = 0.0
        for m in (
            cmp.make_manoeuvre(v, "sine", frequency_hz=1.5),
            cmp.make_manoeuvre(v, "step"),
        ):
            three = cmp.run_linear(v, "linear3", m, DT)
            two = cmp.run_linear(v, "linear2", m, DT)
            res = cmp.compare_traces(v, m, three, two, cmp.Tolerance())
            worst = max(worst, res.outputs["yaw_rate_radps"]["rms_over_peak"])
        gaps[name] = worst
    assert gaps["concic3"] < 1e-3
    assert gaps["car_us"] > 1e-2
    assert gaps["car_us"] > 20 * gaps["concic3"]


def test_steady_roll_of_linear3_matches_the_roll_equation():
    """Steady turn, (4.43) with p = p' = 0: phi = M_s h a_y / (M_s g h - K_phi) (< 0 turning
    left: the body leans out), a check of the roll channel the comparison reports."""
    v = CONCIC3
    m = _step(v, "front", 2.0, duration=None)
    tr = cmp.run_linear(v, "linear3", m, DT)
    a_y = cmp.steady_value(m, tr.time_s, tr.signals["lateral_accel_mps2"])
    phi = cmp.steady_value(m, tr.time_s, tr.signals["roll_rad"])
    ms_h = v.sprung_mass_kg * v.roll_arm_m
    assert a_y > 0
    # The window opens once the slowest (roll) mode has decayed to e^-8 = 3.4e-4.
    expected = ms_h * a_y / (ms_h * GRAVITY_MPS2 - v.roll_stiffness_nm_per_rad)
    assert phi == pytest.approx(expected, rel=1e-3)


# --- CLI -----------------------------------------------------------------------------


def test_cli_json_and_files(tmp_path, capsys):
    out = tmp_path / "cmp"
    rc = main(
        [
            "compare",
            "--vehicle",
            "concic3",
            "--manoeuvre",
            "step",
            "--amplitude",
            "1",
            "--sim",
            "nonlinear3",
            "--models",
            "nonlinear3,linear2",
            "--out",
            str(out),
            "--json",
        ]
    )
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["vehicle"] == "concic3" and data["manoeuvre"] == "step"
    assert data["speed_mps"] == CONCIC3.nominal_speed_mps
    assert set(data["models"]) == {"nonlinear3", "linear2"}
    for entry in data["models"].values():
        assert set(cmp.SUMMARY_KEYS) <= set(entry)
    assert data["models"]["nonlinear3"]["yaw_rate_rms_over_peak"] <= 1e-12  # itself
    assert data["models"]["linear2"]["roll_steady_rel_err"] is None  # no roll state
    # The 2-DOF steady yaw rate in the JSON is the DC gain (5.19)-(5.22) times the step.
    gain = control.dcgain(lin.linear2_ss(CONCIC3, 1.0, "front"))[1]
    steady = data["models"]["linear2"]["outputs"]["yaw_rate_radps"]["steady_model"]
    assert steady == pytest.approx(gain * math.radians(1.0), rel=1e-5)
    for f in ("traces.csv", "metrics.csv", "comparison.json", "response.png", "errors.png"):
        assert (out / f).stat().st_size > 0, f
    header = (out / "traces.csv").read_text().splitlines()[0].split(",")
    assert "sim/yaw_rate_radps" in header and "linear2/y_m" in header


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--manoeuvre", "slalom"], "--manoeuvre: manoeuvre"),
        (["--manoeuvre", "step", "--speed", "-1"], "--speed: speed"),
        (["--manoeuvre", "step", "--speed", "abc"], "--speed: speed"),
        (["--manoeuvre", "step", "--speed", "5"], "(0, 2] m/s"),
        (["--manoeuvre", "step", "--steer", "sideways"], "--steer: steer"),
        (["--manoeuvre", "step", "--amplitude", "50"], "steer limit 44.98 deg"),
        (["--manoeuvre", "step", "--amplitude", "0"], "--amplitude: amplitude"),
        (["--manoeuvre", "sine", "--frequency", "0"], "--frequency: frequency"),
        (["--manoeuvre", "step", "--frequency", "1"], "sine and double_lane_change only"),
        (["--manoeuvre", "step", "--models", "linear9"], "--models: models"),
        (["--manoeuvre", "step", "--sim", "warp"], "--sim: sim"),
        (["--manoeuvre", "step", "--tolerance", "-0.1"], "--tolerance: tolerance"),
        (["--manoeuvre", "step", "--duration", "0.2"], "--duration: duration"),
    ],
)
def test_cli_refuses_bad_input_in_one_line(args, needle, capsys, tmp_path):
    rc = main(["compare", "--vehicle", "concic3", "--sim", "nonlinear3", *args])
    err = capsys.readouterr().err
    assert rc == 2
    assert needle in err
    assert err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize(("vehicle", "steer"), [("tricycle", "rear"), ("diffdrive", "front")])
def test_cli_refuses_steer_the_layout_lacks(vehicle, steer, capsys):
    rc = main(["compare", "--vehicle", vehicle, "--manoeuvre", "step", "--steer", steer])
    err = capsys.readouterr().err
    assert rc == 2 and "--steer: steer" in err and err.count("\n") == 1


def test_cli_refuses_bad_vehicle_file(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('base = "concic3"\nmass_kg = -3.0\n')
    rc = main(["compare", "--vehicle", str(path), "--manoeuvre", "step", "--sim", "nonlinear3"])
    err = capsys.readouterr().err
    assert rc == 2 and "mass_kg" in err and err.count("\n") == 1


# --- the MuJoCo vehicle against the models -------------------------------------------


@pytest.mark.parametrize("speed", [1.0, 2.0])
@pytest.mark.parametrize("mode", ["front", "both", "counter"])
def test_mujoco_matches_3dof_models_within_the_validation_bounds(speed, mode):
    """Issue 3's bounds, 2-degree step: steady yaw rate 3 %, lateral velocity 5 %, roll
    10 %, transient RMS 10 % of the peak, for the nonlinear bicycle and the linear 3-DOF.

    Outputs that are about zero by symmetry (yaw rate and roll under in-phase steer,
    where the vehicle crabs; V_w under counter-phase steer of a vehicle with a close
    to b) are judged against 0.1 x their reference scale (``reference_scales``) rather
    than relative to a near-zero number: at 1 m/s counter-phase, V_w settles at
    1.1e-4 m/s, 0.3 % of the crab speed V A, and the models differ from the sim there
    by 2e-5 m/s, which is 17 % of the residual but 0.06 % of the scale. For every
    other output the judged error is the plain relative one.
    """
    m = cmp.make_manoeuvre(CONCIC3, "step", speed_mps=speed, steer_mode=mode)
    c = cmp.compare(CONCIC3, m, sim_kind="mujoco", models=("nonlinear3", "linear3"))
    for name, res in c.results.items():
        assert res.adequate, (name, res.failed)
        o = res.outputs
        assert abs(o["yaw_rate_radps"]["steady_err_over_scale"]) <= 0.03
        assert abs(o["lateral_speed_mps"]["steady_err_over_scale"]) <= 0.05
        assert abs(o["roll_rad"]["steady_err_over_scale"]) <= 0.10
        for out in LATERAL:
            assert o[out]["rms_over_scale"] <= 0.10, (name, out)
    # The signs agree with equations.md: a left turn (counter-clockwise yaw) rolls the
    # body out (phi < 0) in the sim as in the models.
    if mode != "both":
        yaw = c.sim.signals["yaw_rate_radps"][-1]
        assert yaw > 0 and c.sim.signals["roll_rad"][-1] < 0


def test_mujoco_against_linear3_to_its_error_budget():
    """MuJoCo vs linear 3-DOF, 2-degree front step at 1 m/s, against a budget of
    known differences rather than the loose validation bounds:

    * linearisation, second order in steer: <= delta^2 = 1.2e-3 (see
      ``test_linearisation_error_is_second_order_in_steer``);
    * rolling resistance at the steered units, first order: f_r W |1/2 - b/L| / C_f
      = 1.6e-4 (``test_rolling_resistance_leaves_a_first_order_residual``);
    * transient only: MuJoCo's steering position servo behind the tau filter adds a
      delay D to the first-order lag. D is measured from the sim's own steer angle
      (the area between the ideal lag's step response and the joint angle, over the
      amplitude). A delay D on a lag's step response leaves an error A (D/tau)
      e^(-t/tau), whose RMS over the record T is (D/tau) sqrt(tau / 2T) of the peak A;
      the yaw rate, one more low-pass stage on, may carry up to 25 % more or less.
      Delaying linear3's commands by D (to the 1 ms grid) must then remove most of
      it (below 0.2 %), which shows the servo is the cause.
    """
    v = CONCIC3
    amp = math.radians(2.0)
    m = cmp.make_manoeuvre(v, "step", steer_mode="front", amplitude_rad=amp)
    dt = 0.001
    sim = cmp.run_plant(make_plant("mujoco", v, dt), m, dt, "mujoco")
    ideal = cmp.run_linear(v, "linear3", m, dt, substeps=2)
    res = cmp.compare_traces(v, m, sim, ideal, cmp.Tolerance())
    residual = abs(v.rolling_resistance * v.weight_n * (0.5 - v.cg_to_rear_m / v.wheelbase_m))
    steady_budget = amp**2 + residual / v.cornering_stiffness_front_n_per_rad
    for out in ("yaw_rate_radps", "lateral_speed_mps"):
        assert abs(res.outputs[out]["steady_rel_err"]) <= steady_budget, out
    delay = float(
        np.sum(ideal.signals["front_steer_rad"] - sim.signals["front_steer_rad"]) * dt / amp
    )
    assert 0.0 <= delay <= 0.01  # a servo, not a second lag
    tau, record = v.steer_lag_s, m.duration_s
    delay_budget = (delay / tau) * math.sqrt(tau / (2 * record))
    assert res.outputs["yaw_rate_radps"]["rms_over_peak"] <= 1.25 * delay_budget + amp**2
    delayed = dataclasses.replace(m, start_s=m.start_s + dt * round(delay / dt))
    res_d = cmp.compare_traces(
        v, m, sim, cmp.run_linear(v, "linear3", delayed, dt, substeps=2), cmp.Tolerance()
    )
    assert res_d.outputs["yaw_rate_radps"]["rms_over_peak"] <= 2e-3


def test_cli_default_sim_is_mujoco(tmp_path, capsys):
    rc = main(
        [
            "compare",
            "--vehicle",
            "concic3",
            "--manoeuvre",
            "step",
            "--models",
            "linear3",
            "--out",
            str(tmp_path),
            "--json",
        ]
    )
    assert rc == 0
    data = json.loads(capsys.readouterr().out)
    assert data["sim"] == "mujoco"
    assert data["adequate_models"] == ["linear3"]
    assert abs(data["models"]["linear3"]["yaw_rate_steady_rel_err"]) <= 0.03


def test_a_signal_that_never_moves_has_no_relative_error_and_no_crash():
    """A straight, steady log: the simulated and model signals are all zero, so there is no
    scale to divide by (it was a ZeroDivisionError in concic validate)."""
    from concic.analysis.compare import Manoeuvre, output_metrics

    t = np.linspace(0.0, 2.0, 201)
    zero = np.zeros_like(t)
    m = Manoeuvre("step", "front", 0.0, speed_mps=1.0, start_s=0.1, duration_s=2.0)
    out = output_metrics(m, t, zero, zero, scale_ref=0.0)
    assert out["rms_error"] == 0.0 and out["rms_over_scale"] is None
    assert out["steady_err_over_scale"] is None
