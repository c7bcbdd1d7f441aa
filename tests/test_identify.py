"""Identification (issue 13): excite -> identify -> validate -> run with the fitted vehicle.

The MuJoCo vehicle stands in for the prototype. Noise levels of the repeated fits
(documented in the README): white, independent, on the outputs only (the steering
encoder and the speed are taken as exact):

    yaw rate 0.005 rad/s, lateral acceleration 0.05 m/s^2, roll 0.2 mrad

about 4 %, 7 % and 6 % of the excitation's peaks, a consumer-grade IMU at 100 Hz.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from concic.analysis import identify as ident
from concic.cli import main
from concic.io.logs import VehicleLog, load_log
from concic.plants import make_plant
from concic.run.excite import drive, excitation_log, make_excitation
from concic.vehicles import PRESETS, load_vehicle_file

TRUTH = PRESETS["concic3"]
FIT = (
    "cornering_stiffness_front_n_per_rad",
    "cornering_stiffness_rear_n_per_rad",
    "yaw_inertia_kgm2",
)
OFF = (1.3, 0.7, 1.3)  # the starting vehicle: 30 % off, in both directions
NOISE = {"yaw_rate_radps": 0.005, "lateral_accel_mps2": 0.05, "roll_rad": 2e-4}


def start_vehicle_file(path: Path) -> Path:
    lines = ['base = "concic3"']
    lines += [f"{f} = {getattr(TRUTH, f) * k!r}" for f, k in zip(FIT, OFF, strict=True)]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def mujoco_run(tmp_path_factory) -> Path:
    """A noise-free PRBS excitation of CONCIC III on MuJoCo, through ``concic excite``."""
    root = tmp_path_factory.mktemp("excite")
    code = main(
        [
            "excite",
            "--vehicle",
            "concic3",
            "--signal",
            "prbs",
            "--amplitude-deg",
            "3",
            "--speed",
            "1.0",
            "--duration",
            "20",
            "--out",
            str(root / "run"),
            "--write-signal",
            str(root / "signal.csv"),
        ]
    )
    assert code == 0
    return root


@pytest.fixture(scope="module")
def mujoco_fit(mujoco_run, tmp_path_factory) -> dict:
    root = tmp_path_factory.mktemp("identify")
    start = start_vehicle_file(root / "start.toml")
    out = root / "out"
    argv = ["identify", str(mujoco_run / "run"), "--vehicle", str(start), "--fit", ",".join(FIT)]
    code = main([*argv, "--out", str(out), "--json"])
    assert code == 0
    return json.loads((out / "identify.json").read_text())


def test_mujoco_noise_free_recovers_stiffnesses_and_yaw_inertia_within_3_percent(mujoco_fit):
    for f, k in zip(FIT, OFF, strict=True):
        p = mujoco_fit["parameters"][f]
        assert p["initial"] == pytest.approx(k * getattr(TRUTH, f))
        assert p["estimate"] == pytest.approx(getattr(TRUTH, f), rel=0.03), f
        assert p["std_error"] is not None and p["std_error"] > 0
    assert not mujoco_fit["warnings"]
    assert set(mujoco_fit["fit_percent"]) == {"yaw_rate_radps", "lateral_accel_mps2", "roll_rad"}
    assert mujoco_fit["fit_percent"]["yaw_rate_radps"] > 95.0
    corr = np.array(mujoco_fit["correlation"])
    assert corr.shape == (3, 3) and np.allclose(np.diag(corr), 1.0) and np.allclose(corr, corr.T)


def test_fitted_vehicle_file_is_base_plus_fitted_fields(mujoco_fit):
    import tomllib

    path = Path(mujoco_fit["vehicle_file"])
    data = tomllib.loads(path.read_text())
    assert data["base"] == "concic3"
    assert set(data) == {"base", "name", "note", *FIT}
    fitted = load_vehicle_file(path)  # usable wherever a vehicle file is
    for f in FIT:
        assert getattr(fitted, f) == mujoco_fit["parameters"][f]["estimate"]


def test_fitted_vehicle_through_concic_run_reproduces_the_logged_yaw_rate(
    mujoco_run, mujoco_fit, tmp_path
):
    """The open_loop controller plays the logged steering into the fitted vehicle on the
    linear3 plant (its own RK45 integration, not identify's discretisation). Measured:
    NRMSE 0.00335 against the fit's 0.00337."""
    vehicle_file = mujoco_fit["vehicle_file"]
    scenario = tmp_path / "replay.toml"
    scenario.write_text(
        f"""name = "replay"
plant = "linear3"
plant_options = {{ steer_lag = false }}
[vehicle]
file = "{vehicle_file}"
[path]
shape = "line"
length_m = 100.0
[speed]
speed_mps = 1.0
[controller]
name = "open_loop"
params = {{ file = "{mujoco_run / "run" / "log.csv"}", interpolate = true }}
[simulation]
duration_s = 21.0
physics_dt_s = 0.002
control_dt_s = 0.002
max_offset_m = 100.0
"""
    )
    out = tmp_path / "runs"
    assert main(["run", str(scenario), "--out", str(out), "--no-figures"]) == 0
    (rrd,) = out.glob("replay/*/run.rrd")
    run = load_log(rrd, resample_hz=100.0)
    logged = load_log(mujoco_run / "run")
    n = min(len(run.time_s), len(logged.time_s))
    assert n == len(logged.time_s) and np.allclose(run.time_s[:n], logged.time_s)
    got = ident.nrmse(logged["yaw_rate_radps"], run["yaw_rate_radps"][:n])
    fit_nrmse = 1.0 - mujoco_fit["fit_percent"]["yaw_rate_radps"] / 100.0
    # 5 %: the plant integrates with RK45 under 2 ms held commands, identify exactly
    assert got <= 1.05 * fit_nrmse, (got, fit_nrmse)
    # and the starting vehicle (30 % off) does not
    start = ident.simulate(
        load_vehicle_file(start_vehicle_file(tmp_path / "s.toml")),
        ident.ModelSpec("linear3", lag=False),
        1.0,
        logged.time_s,
        np.column_stack([logged["steer_front_rad"], logged["steer_rear_rad"]]),
        ["yaw_rate_radps"],
    )[0][:, 0]
    assert ident.nrmse(logged["yaw_rate_radps"], start) > 5 * fit_nrmse


def test_validate_on_mujoco_data_judges_models_like_compare(mujoco_run, tmp_path, capsys):
    argv = ["validate", str(mujoco_run / "run"), "--models", "linear3,linear2", "--json"]
    assert main([*argv, "--vehicle", "concic3", "--out", str(tmp_path / "v")]) == 0
    good = json.loads(capsys.readouterr().out)
    assert good["adequate_models"] == ["linear3", "linear2"]
    assert "roll_rad" in good["models"]["linear3"]["outputs"]
    assert "roll_rad" not in good["models"]["linear2"]["outputs"]
    bad_vehicle = tmp_path / "soft.toml"
    # at 1 m/s CONCIC III steers nearly kinematically: only a grossly wrong front stiffness
    # (a tenth) moves the yaw rate beyond compare's 10 % RMS bound
    bad_vehicle.write_text('base = "concic3"\ncornering_stiffness_front_n_per_rad = 350.0\n')
    assert main([*argv, "--vehicle", str(bad_vehicle), "--out", str(tmp_path / "w")]) == 0
    bad = json.loads(capsys.readouterr().out)
    assert bad["adequate_models"] == []
    assert "yaw_rate_radps:rms_over_scale" in bad["models"]["linear3"]["failed"]


# --- analytic repetitions ------------------------------------------------------------------


@pytest.fixture(scope="module")
def analytic_log() -> VehicleLog:
    """The linear3 plant (RK45, its own steering lag) under a PRBS: noise-free outputs."""
    ex = make_excitation(TRUTH, "prbs", 1.0, 3.0, 20.0, seed=1)
    run = drive(make_plant("linear3", TRUTH, 0.01), TRUTH, ex, "linear3")
    return excitation_log(run, "linear3 plant")


def noisy(log: VehicleLog, seed: int) -> VehicleLog:
    rng = np.random.default_rng(seed)
    cols = dict(log.columns)
    for name, sigma in NOISE.items():
        cols[name] = cols[name] + sigma * rng.standard_normal(len(log.time_s))
    return VehicleLog(f"seed {seed}", log.time_s, cols)


def test_truth_within_two_standard_errors_in_90_percent_of_20_noisy_repetitions(analytic_log):
    """Seeds 0-19, starting 30 % off. Of the 60 intervals (3 parameters x 20 fits) at least
    90 % hold the truth; per parameter at least 17 of 20. Measured: 17/20 (C_f), 20/20,
    20/20 here; over seeds 0-99 95, 98 and 98 of 100, the 95.4 % a calibrated 2-sigma interval
    has, so per parameter 18 of 20 would fail a calibrated estimator one time in 14."""
    start = {f: k * getattr(TRUTH, f) for f, k in zip(FIT, OFF, strict=True)}
    truth = np.array([getattr(TRUTH, f) for f in FIT])
    inside = np.zeros(len(FIT), dtype=int)
    for seed in range(20):
        r = ident.identify(TRUTH, noisy(analytic_log, seed), FIT, "linear3", initial=start)
        assert np.all(np.isfinite(r.std_error)) and not r.warnings
        inside += np.abs(r.estimate - truth) <= 2.0 * r.std_error
    assert inside.sum() >= 0.9 * 20 * len(FIT), inside
    assert np.all(inside >= 17), inside


@pytest.mark.parametrize("steer_noise_rad", [0.0, 1e-4])
def test_log_without_lateral_excitation_warns_instead_of_a_confident_number(steer_noise_rad):
    rng = np.random.default_rng(5)
    t = 0.01 * np.arange(2001)
    cols = {
        "steer_front_rad": steer_noise_rad * rng.standard_normal(t.size),
        "steer_rear_rad": steer_noise_rad * rng.standard_normal(t.size),
        "speed_mps": np.full(t.size, 1.0),
        **{name: s * rng.standard_normal(t.size) for name, s in NOISE.items()},
    }
    r = ident.identify(TRUTH, VehicleLog("straight", t, cols), FIT, "linear3")
    text = " ".join(r.warnings)
    assert "cornering_stiffness_front_n_per_rad" in text, r.warnings
    assert "not identifiable" in text or "poorly identified" in text
    d = r.to_dict()["parameters"]["cornering_stiffness_front_n_per_rad"]
    assert d["std_error"] is None or d["std_error"] > 0.25 * d["estimate"]


def test_sensitivity_jacobian_matches_central_differences():
    """Forward sensitivities (6.9)-(6.13) against central differences of the replay."""
    v = TRUTH
    t = 0.01 * np.arange(801)
    steer = np.column_stack([0.05 * np.sin(3.1 * t) * (t > 0.5), 0.03 * np.sin(1.7 * t + 1)])
    outputs = ["yaw_rate_radps", "lateral_accel_mps2", "roll_rad"]
    for kind, lag, fit in (
        ("linear3", True, (*FIT, "roll_stiffness_nm_per_rad", "steer_lag_s", "cg_to_front_m")),
        ("linear2", False, (*FIT, "mass_kg")),
    ):
        spec = ident.ModelSpec(kind, lag)
        outs = outputs if kind == "linear3" else outputs[:2]
        _, dy = ident.simulate(v, spec, 1.2, t, steer, outs, fit)
        for j, f in enumerate(fit):
            h = 1e-5 * getattr(v, f)
            up = ident.simulate(v, spec, 1.2, t, steer, outs, values={f: getattr(v, f) + h})[0]
            dn = ident.simulate(v, spec, 1.2, t, steer, outs, values={f: getattr(v, f) - h})[0]
            fd = (up - dn) / (2 * h)
            scale = np.max(np.abs(fd), axis=0)
            assert np.all(scale > 0), (kind, f)
            assert np.allclose(dy[j], fd, atol=1e-6 * scale.max(), rtol=1e-5), (kind, f)


def test_replay_matches_the_linear_plant():
    """identify's exact discretisation against the linear3 plant's RK45 on the same input:
    the plant steers through its lag (smooth angles, which identify takes as linear between
    samples). Measured: 0.05 % (yaw rate) and 0.13 % (roll) of the peak."""
    ex = make_excitation(TRUTH, "chirp", 1.0, 2.0, 8.0)
    run = drive(make_plant("linear3", TRUTH, 0.01), TRUTH, ex, "linear3")
    log = excitation_log(run, "x")
    steer = np.column_stack([log["steer_front_rad"], log["steer_rear_rad"]])
    outs = ["yaw_rate_radps", "roll_rad"]
    y, _ = ident.simulate(TRUTH, ident.ModelSpec("linear3", False), 1.0, log.time_s, steer, outs)
    for i, name in enumerate(outs):
        peak = np.max(np.abs(log[name]))
        assert peak > 0 and np.max(np.abs(y[:, i] - log[name])) < 0.005 * peak, name


def test_fit_refusals_name_the_flag(tmp_path, capsys):
    t = 0.01 * np.arange(100)
    cols = {c: np.sin(t + k) * 0.01 for k, c in enumerate(("steer_front_rad", *NOISE))}
    data = str(
        VehicleLog("x", t, {**cols, "speed_mps": np.ones_like(t)}).to_csv(tmp_path / "l.csv")
    )
    cases = [
        (["--fit", "wheel_radius_m"], "--fit", "cannot be fitted"),
        (["--fit", FIT[0] + "," + FIT[0]], "--fit", "twice"),
        (["--fit", "roll_stiffness_nm_per_rad", "--model", "linear2"], "--fit", "no roll"),
        (["--fit", FIT[0], "--model", "nonlinear9"], "--model", "must be one of"),
        (["--fit", "steer_lag_s", "--model", "nonlinear3"], "--fit", "linear models only"),
    ]
    for extra, flag, words in cases:
        out = tmp_path / "out"
        code = main(["identify", data, "--vehicle", "concic3", *extra, "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert code == 2 and len(err.splitlines()) == 1, err
        assert flag in err and words in err, err
        assert not out.exists()


def test_nonlinear3_sensitivities_match_central_differences_and_the_linear_model():
    from concic.analysis.identify_nonlinear import simulate_nonlinear3

    t = 0.02 * np.arange(101)
    steer = np.column_stack([0.05 * np.sin(3.1 * t) * (t > 0.5), 0.03 * np.sin(1.7 * t + 1)])
    speed = 1.0 + 0.05 * np.sin(0.5 * t)
    outs = ["yaw_rate_radps", "lateral_accel_mps2", "roll_rad"]
    fit = (FIT[0], FIT[2])
    _, dy = simulate_nonlinear3(TRUTH, t, steer, speed, outs, fit, substeps=2)
    for j, f in enumerate(fit):
        h = 1e-4 * getattr(TRUTH, f)
        up = simulate_nonlinear3(TRUTH, t, steer, speed, outs, (), {f: getattr(TRUTH, f) + h}, 2)
        dn = simulate_nonlinear3(TRUTH, t, steer, speed, outs, (), {f: getattr(TRUTH, f) - h}, 2)
        fd = (up[0] - dn[0]) / (2 * h)
        assert np.allclose(dy[j], fd, rtol=1e-5, atol=1e-6 * np.max(np.abs(fd))), f
    # at small steer and constant speed the nonlinear bicycle is the linear 3-DOF model
    small = 0.1 * steer
    y_nl, _ = simulate_nonlinear3(TRUTH, t, small, np.ones_like(t), outs, substeps=4)
    y_lin, _ = ident.simulate(TRUTH, ident.ModelSpec("linear3", False), 1.0, t, small, outs)
    assert np.all(np.max(np.abs(y_nl - y_lin), axis=0) < 0.03 * np.max(np.abs(y_lin), axis=0))
