"""Sweeps: sweep files and sampling, the results table, the Dask executor (a failing run, a
hung run, a killed worker, resume), the report, and the CLI's refusals."""

from __future__ import annotations

import math
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from _scenarios import SWEEP_BASE as BASE

from concic.cli import main
from concic.core.errors import InputError


def write(tmp_path: Path, text: str, name: str = "sweep.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def base_file(tmp_path: Path, duration: float = 1.0) -> Path:
    return write(tmp_path, BASE.format(duration=duration), "base.toml")


# --- sweep files and sampling (no cluster) ------------------------------------------------


def test_grid_is_every_combination_of_lists_and_levels(tmp_path: Path) -> None:
    from concic.run.sweep import expand, load_sweep

    base_file(tmp_path)
    sweep = write(
        tmp_path,
        """
scenario = "base.toml"
[parameters]
speed.speed_mps = [0.5, 1.0]
"controller.params.k_heading" = { low = 0.2, high = 1.0, levels = 3 }
""",
    )
    runs = expand(load_sweep(sweep))
    pairs = {
        (r.values["speed.speed_mps"], round(r.values["controller.params.k_heading"], 12))
        for r in runs
    }
    assert pairs == {(v, k) for v in (0.5, 1.0) for k in (0.2, 0.6, 1.0)}
    # each generated scenario carries its values
    for r in runs:
        assert r.scenario_data["speed"]["speed_mps"] == r.values["speed.speed_mps"]
        assert r.scenario_data["controller"]["params"]["k_heading"] == pytest.approx(
            r.values["controller.params.k_heading"]
        )
    assert len({r.scenario_hash for r in runs}) == 6


def test_latin_hypercube_puts_one_sample_in_each_stratum(tmp_path: Path) -> None:
    from concic.run.sweep import load_sweep, sample_values

    base_file(tmp_path)
    n = 16
    sweep = write(
        tmp_path,
        f"""
scenario = "base.toml"
[parameters]
"initial.offset_m" = {{ low = -0.2, high = 0.2 }}
"speed.speed_mps" = {{ low = 0.5, high = 1.5 }}
[sampling]
method = "latin_hypercube"
samples = {n}
seed = 3
""",
    )
    values = sample_values(load_sweep(sweep))
    for key, (lo, hi) in (("initial.offset_m", (-0.2, 0.2)), ("speed.speed_mps", (0.5, 1.5))):
        x = np.array([v[key] for v in values])
        strata = np.floor((x - lo) / (hi - lo) * n).astype(int)
        assert sorted(strata) == list(range(n))


def test_distributions_map_the_unit_interval_by_their_inverse_cdf() -> None:
    from scipy.stats import norm

    from concic.run.sweep import Parameter

    u = np.array([0.5])
    assert Parameter("x", low=2.0, high=8.0, distribution="log_uniform").from_unit(u)[
        0
    ] == pytest.approx(4.0)
    assert Parameter("x", distribution="normal", mean=3.0, std=2.0).from_unit(u)[
        0
    ] == pytest.approx(3.0)
    # truncated to [mean, +inf): the median of the half-normal is mean + std z_0.75
    half = Parameter("x", low=3.0, distribution="normal", mean=3.0, std=2.0)
    assert half.from_unit(u)[0] == pytest.approx(3.0 + 2.0 * norm.ppf(0.75))
    draws = half.from_unit(np.random.default_rng(0).random(2000))
    assert min(draws) >= 3.0


def test_sobol_design_has_n_times_d_plus_2_runs(tmp_path: Path) -> None:
    from concic.run.sweep import load_sweep, sample_values

    base_file(tmp_path)
    sweep = write(
        tmp_path,
        """
scenario = "base.toml"
[parameters]
"initial.offset_m" = { low = -0.2, high = 0.2 }
"speed.speed_mps" = { low = 0.5, high = 1.5 }
"controller.params.k_heading" = { low = 0.2, high = 1.0 }
[sampling]
method = "sobol"
samples = 8
""",
    )
    assert len(sample_values(load_sweep(sweep))) == 8 * (3 + 2)


def test_relative_range_and_mass_keep_the_vehicle_valid(tmp_path: Path) -> None:
    """``relative`` scales the preset's own value; a lighter concic3 (sprung 120 of 150 kg)
    at 0.7 x mass would be refused with its sprung mass held, so the sweep scales it."""
    from concic.run.sweep import expand, load_sweep
    from concic.vehicles import resolve_vehicle

    base_file(tmp_path)
    text = (tmp_path / "base.toml").read_text().replace('"tricycle"', '"concic3"')
    text = text.replace('name = "proportional"', 'name = "lqr_double"')
    write(tmp_path, text, "base.toml")
    preset = resolve_vehicle("concic3")
    with pytest.raises(InputError, match="sprung_mass_kg"):
        resolve_vehicle("concic3", {"mass_kg": 0.7 * preset.mass_kg})
    sweep = write(
        tmp_path,
        """
scenario = "base.toml"
[parameters]
"vehicle.overrides.mass_kg" = [105.0]
"vehicle.overrides.cornering_stiffness_front_n_per_rad" = { low = 0.8, high = 1.2, levels = 2, relative = true }
""",  # noqa: E501
    )
    runs = expand(load_sweep(sweep))
    c_f = sorted(r.values["vehicle.overrides.cornering_stiffness_front_n_per_rad"] for r in runs)
    assert c_f == pytest.approx([0.8 * preset.cornering_stiffness_front_n_per_rad, 1.2 * 3500.0])
    overrides = runs[0].scenario_data["vehicle"]["overrides"]
    assert overrides["sprung_mass_kg"] == pytest.approx(120.0 * 105.0 / 150.0)


def test_scenario_hash_ignores_names_and_sees_values(tmp_path: Path) -> None:
    from concic.run.scenario import load_scenario
    from concic.run.sweep import scenario_hash

    path = base_file(tmp_path)
    a = load_scenario(path)
    assert scenario_hash(a) == scenario_hash(load_scenario(path, ['name="other"']))
    assert scenario_hash(a) != scenario_hash(load_scenario(path, ["initial.offset_m=0.2"]))
    assert scenario_hash(a) != scenario_hash(load_scenario(path, ["seed=1"]))


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ('[parameters]\n"speed.speed_mps" = [1.0, 100.0]', "run 1 (speed.speed_mps=100): speed"),
        ('[parameters]\n"speed.speed_mps" = [1.0]\n[sampling]\nmethod = "mc"', "sampling.method"),
        ('[parameters]\n"speed.speed_mps" = { low = 1.0 }', "parameters.speed.speed_mps"),
        ('[parameters]\n"speed.speed_mps" = { low = 1, high = 2 }', "levels"),
        ("[parameters]\n", "parameters"),
        ('[parameters]\n"speed.nope" = [1.0]', "speed.nope"),
    ],
)
def test_bad_sweep_is_refused_in_one_line_and_writes_nothing(
    tmp_path: Path, capsys, body: str, field: str
) -> None:
    base_file(tmp_path)
    sweep = write(tmp_path, f'scenario = "base.toml"\n{body}\n')
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("concic: error: ") and str(sweep) in err
    assert field in err
    assert "\n" not in err
    assert not out.exists()


def test_unknown_base_scenario_is_refused(tmp_path: Path, capsys) -> None:
    sweep = write(tmp_path, 'scenario = "no_such"\n[parameters]\nseed = [0]\n')
    assert main(["sweep", str(sweep), "--out", str(tmp_path / "o")]) == 2
    assert "scenario" in capsys.readouterr().err


# --- the results table --------------------------------------------------------------------


def test_partial_table_reads_whole_parts_only_and_keeps_the_last_row_of_a_hash(
    tmp_path: Path,
) -> None:
    import pyarrow as pa

    from concic.run import results_table as rt

    schema = rt.schema({"x": pa.float64()})
    w = rt.ResultsWriter(tmp_path, schema, flush_every_s=1e9)
    w.add({"index": 0, "scenario_hash": "a", "status": "error", "x": 1.0})
    w.flush()
    w.add({"index": 1, "scenario_hash": "b", "status": "completed", "x": 2.0})
    w.add({"index": 0, "scenario_hash": "a", "status": "completed", "x": 1.0})
    w.flush()
    # a writer killed mid-write leaves only its temporary file: not part of the table
    (tmp_path / rt.TABLE_NAME / ".part-9.parquet.tmp").write_bytes(b"PAR1 half a file")
    table = rt.read_results(tmp_path)
    rows = {h: s for h, s in zip(*(table.column(c).to_pylist() for c in ("scenario_hash",
            "status")), strict=True)}  # fmt: skip
    assert rows == {"a": "completed", "b": "completed"}
    assert table.num_rows == 2
    rt.compact(tmp_path)
    assert len(rt.parts(tmp_path)) == 1 and rt.read_results(tmp_path).num_rows == 2


# --- the executor in this process ----------------------------------------------------------


def _raises() -> None:
    raise ValueError("bad value in a task")


def _spins() -> None:
    while True:
        pass


def test_executor_reports_errors_and_stops_a_hung_task(tmp_path: Path) -> None:
    from concic.run.executor import Executor, Task

    got = {}
    with Executor(in_process=True, time_limit_s=0.5, progress=False) as ex:
        counts = ex.run(
            [Task("e", _raises), Task("h", _spins), Task("ok", math.sqrt, (4.0,))],
            lambda o: got.setdefault(o.key, o) and None,
        )
    assert counts == {"ok": 1, "timeout": 1, "error": 1, "interrupted": 0}
    assert got["ok"].value == 2.0
    assert got["e"].value == "ValueError: bad value in a task"
    assert "Traceback" in got["e"].detail
    assert 0.5 <= got["h"].wall_time_s < 5.0


# --- sweeps on a local Dask cluster --------------------------------------------------------


def test_sweep_rows_failures_timeouts_and_resume(tmp_path: Path) -> None:
    """Six runs on two workers: completed, raising (error with its reason) and hanging
    (timeout) controllers; the rows' metrics are a direct run's; a rerun runs nothing, and a
    longer list runs only the new values."""
    from concic.run.results_table import read_results
    from concic.run.runner import run_scenario
    from concic.run.scenario import load_scenario
    from concic.run.sweep_run import run_sweep

    # 1.5 s: the failing controller raises at t = 1 s, a control step the run must reach
    base_file(tmp_path, duration=1.5)
    text = """
scenario = "base.toml"
[parameters]
"controller.name" = ["proportional", "_standin:FailingController", "_standin:HangingController"]
"initial.offset_m" = [{offsets}]
"""
    sweep = write(tmp_path, text.format(offsets="0.1, 0.2"))
    out = tmp_path / "out"
    report = run_sweep(sweep, out, workers=2, time_limit_s=10.0)
    assert report == {
        "runs_total": 6,
        "runs_done": 6,
        "runs_skipped": 0,
        "runs_failed": 4,
        "results": str(out / "results.parquet"),
    }
    rows = {r["index"]: r for r in read_results(out).to_pylist()}
    assert sorted(rows) == list(range(6))
    hashes = {r["scenario_hash"] for r in rows.values()}
    for r in rows.values():
        name = r["controller.name"]
        if name == "proportional":
            assert r["status"] == "completed"
            direct = run_scenario(
                load_scenario(tmp_path / "base.toml", [f"initial.offset_m={r['initial.offset_m']}"])
            )
            assert r["rms_offset_m"] == direct.summary["rms_offset_m"]
            assert r["max_abs_offset_m"] == direct.summary["max_abs_offset_m"]
        elif name.endswith("FailingController"):
            assert r["status"] == "error"  # an exception is an error, not a divergence
            assert "controller bug for the test" in r["reason"]
            assert r["rms_offset_m"] is None
        else:
            assert r["status"] == "timeout"
            assert "10 s" in r["reason"] and r["rms_offset_m"] is None
            assert r["wall_time_s"] >= 10.0
    again = run_sweep(sweep, out)  # nothing to run: no cluster is started
    assert (again["runs_done"], again["runs_skipped"]) == (0, 6)
    # a longer list (as after an interrupted sweep): only the runs not in the table run
    sweep = write(tmp_path, text.format(offsets="0.1, 0.2, 0.3").replace(
        ', "_standin:HangingController"', ""))  # fmt: skip
    more = run_sweep(sweep, out, workers=2)
    assert (more["runs_total"], more["runs_skipped"], more["runs_done"]) == (6, 4, 2)
    rows = read_results(out).to_pylist()
    assert len(rows) == 8
    assert {r["initial.offset_m"] for r in rows if r["scenario_hash"] not in hashes} == {0.3}


def test_killed_worker_loses_only_its_runs_which_are_retried(tmp_path: Path) -> None:
    from concic.run.results_table import read_results
    from concic.run.sweep_run import run_sweep

    base_file(tmp_path, duration=2.0)
    sweep = write(
        tmp_path,
        'scenario = "base.toml"\n[parameters]\n"initial.offset_m" = '
        "[0.02, 0.04, 0.06, 0.08, 0.1, 0.12, 0.14, 0.16]\n",
    )
    killed: dict[str, list] = {}

    def kill_one(row: dict, executor) -> None:
        if killed:
            return
        busy = {w: keys for w, keys in executor.client.processing().items() if keys}
        if not busy:
            return
        address, keys = next(iter(busy.items()))
        killed[address] = [int(k.split("-")[1]) for k in keys]
        os.kill(executor.worker_pids[address], signal.SIGKILL)

    report = run_sweep(sweep, tmp_path / "out", workers=2, on_row=kill_one)
    assert killed, "no worker was busy when the first run finished"
    ((address, lost),) = killed.items()
    rows = {r["index"]: r for r in read_results(tmp_path / "out").to_pylist()}
    assert report["runs_done"] == 8 and sorted(rows) == list(range(8))
    assert all(r["status"] == "completed" for r in rows.values())
    for index in lost:  # the runs in flight on the killed worker finished elsewhere
        assert rows[index]["worker"] != address


def test_cli_sweep_json_and_report(tmp_path: Path, capsys) -> None:
    import json

    base_file(tmp_path, duration=0.4)
    sweep = write(
        tmp_path,
        """
scenario = "base.toml"
[parameters]
"initial.offset_m" = { low = 0.05, high = 0.3 }
"controller.params.k_heading" = { low = 0.4, high = 1.2 }
[sampling]
method = "random"
samples = 24
seed = 2
""",
    )
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--workers", "2", "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["runs_total"] == 24 and report["runs_done"] == 24
    assert main(["sweep-report", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["statuses"] == {"completed": 24}
    for name in ("failures.png", "histograms.png", "metric_rms_offset_m.png", "indices.csv"):
        assert (out / "report" / name).is_file()
    # the loop is linear in the errors, so the RMS offset is proportional to e_d(0) (x6 over
    # its range) while k_heading only reshapes the decay: e_d(0) carries most of the variance
    s1 = {r["parameter"]: r["S1"] for r in rep["indices"] if r["metric"] == "rms_offset_m"}
    assert s1["initial.offset_m"] > 0.6
    assert s1["initial.offset_m"] > s1["controller.params.k_heading"] + 0.4


def test_ctrl_c_stops_the_sweep_cleanly_and_keeps_the_rows(tmp_path: Path) -> None:
    """SIGINT to the whole process group, as a terminal's Ctrl-C: exit 130, no traceback
    (the workers ignore it, the client stops them), and the rows written stay readable."""
    import subprocess
    import sys
    import time

    from concic.run import results_table

    base_file(tmp_path, duration=3.0)
    # enough runs that the first rows are on disk long before the last run ends, however
    # fast the runs have become
    offsets = ", ".join(f"{0.005 * i:.3f}" for i in range(1, 101))
    sweep = write(
        tmp_path, f'scenario = "base.toml"\n[parameters]\n"initial.offset_m" = [{offsets}]\n'
    )
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "concic", "sweep", str(sweep), "--out", str(out)]
    proc = subprocess.Popen(
        [*argv, "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
        # a non-interactive shell may have left SIGINT ignored for its children
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 240
    while not results_table.parts(out) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.2)
    assert proc.poll() is None, "the sweep ended before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert "interrupted" in err
    rows = results_table.read_results(out).to_pylist()
    assert 1 <= len(rows) < 100
    assert all(r["status"] == "completed" for r in rows)


def test_shipped_sweeps_load_and_generate_valid_scenarios() -> None:
    from concic.core.resources import scenarios_dir
    from concic.run.sweep import expand, load_sweep, sample_values

    folder = scenarios_dir() / "sweeps"
    grid = expand(load_sweep(folder / "fig7_7_speed_gain.toml"))
    assert len(grid) == 16 and all(r.scenario_data["plant"] == "nonlinear3" for r in grid)
    mc = load_sweep(folder / "concic3_monte_carlo.toml")
    values = sample_values(mc)
    assert len(values) == 64
    mass = np.array([v["vehicle.overrides.mass_kg"] for v in values])
    assert mass.min() >= 0.8 and mass.max() <= 1.2  # factors, before relative scaling
    wind = np.array([v["disturbances.side_wind_n"] for v in values])
    assert np.all(np.abs(wind) <= 30.0)


def test_batch_time_limit_stops_a_hung_run_without_blocking_the_others(
    tmp_path: Path, capsys
) -> None:
    import json

    good = base_file(tmp_path, duration=0.5)
    hung = write(
        tmp_path,
        good.read_text().replace('"proportional"', '"_standin:HangingController"'),
        "hung.toml",
    )
    argv = ["batch", str(hung), str(good), "--workers", "2", "--time-limit", "20", "--json"]
    assert main([*argv, "--out", str(tmp_path / "out"), "--no-figures"]) == 3
    summaries = json.loads(capsys.readouterr().out)
    assert [s["status"] for s in summaries] == ["timeout", "completed"]
    assert "wall-time limit of 20 s" in summaries[0]["reason"]
    # the run that left no summary of its own is still named by its controller and plant
    assert summaries[0]["controller"] == "_standin:HangingController"
    assert summaries[0]["plant"] == summaries[1]["plant"] == "kinematic"
