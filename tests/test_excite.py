"""Excitation signals and ``concic excite``: limits, refusals, the run folder."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from concic.cli import main
from concic.core.units import GRAVITY_MPS2
from concic.io.logs import load_log
from concic.run.excite import (
    GRIP_FRACTION,
    LEAD_IN_S,
    SIGNALS,
    make_excitation,
    steady_lateral_accel_mps2,
)
from concic.vehicles import PRESETS

V = PRESETS["concic3"]


@pytest.mark.parametrize("signal", SIGNALS)
def test_signals_stay_within_the_amplitude_and_start_after_a_straight_lead_in(signal):
    ex = make_excitation(V, signal, 1.0, 3.0, 20.0)
    t = ex.times()
    u = ex.commands(t)
    amp = math.radians(3.0)
    assert np.max(np.abs(u)) <= amp + 1e-15
    assert np.max(np.abs(u)) > 0.9 * amp  # it does excite
    assert np.all(u[t < LEAD_IN_S] == 0.0)
    # the rear axle's own signal, nearly uncorrelated with the front's: C_f and C_r separate
    corr = np.corrcoef(u[t >= LEAD_IN_S, 0], u[t >= LEAD_IN_S, 1])[0, 1]
    assert abs(corr) < 0.3, corr


def test_single_steer_layouts_steer_the_front_only():
    ex = make_excitation(PRESETS["tricycle"], "chirp", 1.0, 2.0, 10.0)
    assert np.all(ex.commands(ex.times())[:, 1] == 0.0)


def test_steady_lateral_accel_is_the_kinematic_turn_at_low_speed():
    # counter-phase steer delta at speed V: a_y -> V^2 2 tan(delta) / L when slip vanishes
    d = 1e-3
    a_y = steady_lateral_accel_mps2(V, 0.1, d, -d)
    assert a_y == pytest.approx(0.1**2 * 2 * d / V.wheelbase_m, rel=1e-3)


def refused(capsys, argv, out):
    code = main([*argv, "--out", str(out)])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1, err
    assert not out.exists()
    return err


@pytest.mark.parametrize(
    "extra, words",
    [
        (["--amplitude-deg", "50"], ("--amplitude-deg", "steer limit 44.98 deg")),
        (["--amplitude-deg", "40", "--speed", "2"], ("--amplitude-deg", "mu g", "at most")),
        (["--speed", "3"], ("--speed", "max_speed_mps")),
        (["--signal", "square"], ("--signal", "chirp, prbs, steps")),
        (["--duration", "1"], ("--duration", ">= 2")),
        (["--plant", "warp"], ("--plant", "mujoco")),
        (["--seed", "x"], ("--seed",)),
    ],
)
def test_excite_refusals(tmp_path, capsys, extra, words):
    err = refused(capsys, ["excite", "--vehicle", "concic3", *extra], tmp_path / "out")
    for word in words:
        assert word in err, err


def test_grip_bound_is_where_the_steady_lateral_accel_reaches_it():
    bound = GRIP_FRACTION * V.tyre_friction_coefficient * GRAVITY_MPS2
    a_y = steady_lateral_accel_mps2(V, 2.0, 1.0, -1.0)  # per radian of counter-phase steer
    limit_deg = math.degrees(bound / a_y)
    make_excitation(V, "chirp", 2.0, 0.99 * limit_deg, 10.0)
    with pytest.raises(Exception, match="mu g"):
        make_excitation(V, "chirp", 2.0, 1.01 * limit_deg, 10.0)


def test_excite_writes_a_run_folder_and_the_signal(tmp_path, capsys):
    out = tmp_path / "run"
    signal = tmp_path / "signal.csv"
    argv = ["excite", "--vehicle", "concic3", "--plant", "linear3", "--signal", "steps"]
    argv += ["--duration", "10", "--out", str(out), "--write-signal", str(signal), "--json"]
    assert main(argv) == 0
    summary = json.loads(capsys.readouterr().out)
    for name in ("run.rrd", "summary.json", "log.csv", "steering.png", "yaw_rate.png"):
        assert (out / name).is_file(), name
    assert summary["plant"] == "linear3" and summary["excitation"]["signal"] == "steps"
    # the recording and the CSV export hold the same log
    from_rrd, from_csv = load_log(out), load_log(out / "log.csv")
    assert np.allclose(from_rrd.time_s, from_csv.time_s, rtol=0, atol=1e-9)  # rerun: int ns
    for col in ("steer_front_rad", "yaw_rate_radps", "lateral_accel_mps2", "roll_rad"):
        assert np.allclose(from_rrd[col], from_csv[col], rtol=0, atol=1e-12), col
    # steps of 2 deg at 1 m/s stay far inside the grip bound
    assert summary["max_abs_lateral_accel_mps2"] < GRIP_FRACTION * 0.8 * GRAVITY_MPS2
    with signal.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["time_s", "steer_front_cmd_rad", "steer_rear_cmd_rad", "speed_mps"]
    front = np.array([float(r[1]) for r in rows[1:]])
    assert np.max(np.abs(front)) == pytest.approx(math.radians(2.0))


def test_write_signal_only(tmp_path):
    signal = tmp_path / "s.csv"
    assert main(["excite", "--vehicle", "concic3", "--write-signal", str(signal), "--no-run"]) == 0
    assert signal.is_file() and not (tmp_path / "runs").exists()
