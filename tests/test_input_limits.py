"""Issue 10's bad-input reproducers: each refused in one line, exit 2, nothing written.

Each case crashed, hung or ran for minutes before (named in the test); the sizes that cost
memory or time are bounded (docs/scenarios.md says why each bound is where it is).
"""

from __future__ import annotations

import copy
import json
import os
import threading
from pathlib import Path

import pytest
from test_scenario import BASE, edited, write

from concic.cli import main
from concic.core.errors import InputError
from concic.paths import make_path
from concic.paths.spec import MAX_PATH_LENGTH_M, MAX_SEGMENTS
from concic.paths.waypoints import MAX_WAYPOINTS
from concic.run.scenario import dumps_toml, load_scenario
from concic.vehicles import PRESETS, resolve_vehicle, vehicle_from_mapping

ONE_METRE = {"type": "line", "length_m": 1.0}


def refused(capsys, argv: list[str], out: Path | None = None) -> str:
    """Run the CLI; assert exit 2, one stderr line, no traceback, nothing written."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    if out is not None:
        assert not out.exists()
    return err


def run_refused(capsys, tmp_path: Path, data: dict, field: str) -> str:
    path = write(tmp_path, data)
    out = tmp_path / "out"
    err = refused(capsys, ["run", str(path), "--out", str(out)], out)
    assert str(path) in err and f": {field}: " in err, err
    return err


# --- files that are not UTF-8 TOML, or not files -------------------------------------------


def test_non_utf8_scenario_refused_in_run_batch_and_sensitivity(tmp_path, capsys):
    """A Latin-1 byte in a scenario raised UnicodeDecodeError in all three commands."""
    path = tmp_path / "latin1.toml"
    path.write_bytes(dumps_toml(BASE).encode() + b'\ndescription = "caf\xe9"\n')
    out = tmp_path / "out"
    for argv in (
        ["run", str(path), "--out", str(out)],
        ["batch", str(path), "--out", str(out), "--jobs", "1"],
        ["sensitivity", "--scenario", str(path), "--out", str(out)],
    ):
        err = refused(capsys, argv, out)
        assert f"{path}: toml: not UTF-8" in err, err


def test_non_utf8_vehicle_file_named_by_a_scenario(tmp_path, capsys):
    vehicle = tmp_path / "v.toml"
    vehicle.write_bytes(b'base = "concic3"\nname = "\xff\xfe"\n')
    data = copy.deepcopy(BASE)
    data["vehicle"] = {"file": str(vehicle)}
    path = write(tmp_path, data)
    err = refused(capsys, ["run", str(path), "--out", str(tmp_path / "out")], tmp_path / "out")
    assert "not UTF-8" in err and str(vehicle) in err


def _in_thread(fn, timeout_s: float = 20.0):
    """Call fn in a thread; a FIFO opened for reading would block it forever."""
    result: dict = {}

    def target():
        try:
            result["value"] = fn()
        except BaseException as err:  # the test reports it below
            result["error"] = err

    t = threading.Thread(target=target, daemon=True)
    t.start()
    t.join(timeout_s)
    assert not t.is_alive(), "blocked on the FIFO"
    if "error" in result:
        raise result["error"]
    return result["value"]


def test_fifo_as_scenario_vehicle_or_waypoints_is_refused_before_opening(tmp_path, capsys):
    """A FIFO blocked the read forever (issue 10). POSIX only, as concic's tested platforms."""
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    assert _in_thread(lambda: main(["run", str(fifo), "--out", str(out)])) == 2
    assert _in_thread(lambda: main(["vehicle", "show", str(fifo)])) == 2
    csv_fifo = tmp_path / "pipe.csv"
    os.mkfifo(csv_fifo)
    with pytest.raises(InputError) as info:
        _in_thread(lambda: make_path({"shape": "waypoints", "file": str(csv_fifo)}, "s.toml"))
    assert "not a regular file" in info.value.message
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2 and all("not a regular file" in line for line in err), err
    assert not out.exists()


# --- sizes that cost memory or time ----------------------------------------------------------


@pytest.mark.parametrize(
    "path_table, field",
    [
        # MemoryError before: 2 pi 1e12 m of nodes every 0.02 m
        ({"shape": "circle", "radius_m": 1e12}, "path.radius_m"),
        # OverflowError before: ceil(1e308 / 0.02)
        ({"shape": "line", "length_m": 1e308}, "path.length_m"),
        # 1e5 m: a 1 s run took 30 s and 2.4 GB building the path
        ({"shape": "line", "length_m": 1e5}, "path.length_m"),
        ({"shape": "sine", "amplitude_m": 1.0, "wavelength_m": 10.0, "cycles": 5e3}, "path.cycles"),
        ({"shape": "spiral", "start_radius_m": 900, "end_radius_m": 5, "turns": 9}, "path.turns"),
        # a 5e-324 m clothoid divided its curvature change by ~0
        (
            {
                "shape": "composite",
                "segments": [{"type": "clothoid", "length_m": 5e-324, "end_curvature_per_m": 0.1}],
            },
            "path.segments[0].length_m",
        ),
        (
            {"shape": "composite", "segments": [ONE_METRE] * (MAX_SEGMENTS + 1)},
            "path.segments",
        ),
        (
            {"shape": "composite", "segments": [{"type": "line", "length_m": 9000.0}] * 2},
            "path.segments",
        ),
    ],
)  # fmt: skip
def test_path_sizes_are_bounded(tmp_path, capsys, path_table, field):
    err = run_refused(capsys, tmp_path, edited(path=path_table), field)
    assert "allowed" in err or "must be" in err


def test_path_length_bound_is_the_documented_one():
    """Just inside the bound builds; the same shape just outside is refused."""
    inside = make_path({"shape": "line", "length_m": MAX_PATH_LENGTH_M}, "s")
    assert inside.length_m == pytest.approx(MAX_PATH_LENGTH_M)
    with pytest.raises(InputError) as info:
        make_path({"shape": "line", "length_m": MAX_PATH_LENGTH_M * 1.001}, "s")
    assert info.value.field == "length_m"


def test_waypoint_count_is_bounded(tmp_path):
    csv = tmp_path / "many.csv"
    csv.write_text("x_m,y_m\n" + "".join(f"{0.01 * i},0\n" for i in range(MAX_WAYPOINTS + 2)))
    with pytest.raises(InputError) as info:
        make_path({"shape": "waypoints", "file": str(csv)}, "s.toml")
    assert f"more than {MAX_WAYPOINTS} rows" in info.value.message


def test_run_step_counts_are_bounded(tmp_path, capsys):
    """3600 s at the smallest physics step was 3.6e8 steps (hours); refused up front."""
    data = edited(
        simulation__duration_s=3600.0, simulation__physics_dt_s=1e-5, simulation__control_dt_s=1e-3
    )
    err = run_refused(capsys, tmp_path, data, "simulation.duration_s")
    assert "physics steps" in err


def test_characterize_speed_1e308_is_refused(capsys):
    """numpy raised LinAlgError ("Array must not contain infs or NaNs") before."""
    err = refused(capsys, ["characterize", "--vehicle", "concic3", "--speed", "1e308"])
    assert "--speed" in err and "<= 1000" in err


# --- values that crashed a plant -------------------------------------------------------------


def test_tiny_wheel_radius_refused(tmp_path, capsys):
    """A 1e-200 m wheel radius raised ZeroDivisionError in the plant."""
    data = edited(vehicle__overrides={"wheel_radius_m": 1e-200})
    err = run_refused(capsys, tmp_path, data, "vehicle.overrides.wheel_radius_m")
    assert ">= 0.01" in err
    with pytest.raises(InputError) as info:
        vehicle_from_mapping({"base": "concic3", "wheel_radius_m": 1e-200}, "v.toml")
    assert info.value.field == "wheel_radius_m"


def test_plant_given_as_an_array_is_refused(tmp_path, capsys):
    err = run_refused(capsys, tmp_path, edited(plant=["mujoco"]), "plant")
    assert "one of" in err and "mujoco" in err


@pytest.mark.parametrize(
    "name, words",
    [("run\x00name", "control characters"), ("x" * 256, "at most 255 bytes"), ("é" * 128, "255")],
)
def test_bad_names_are_refused(tmp_path, capsys, name, words):
    """A NUL in the name, or a name longer than a file name may be, failed at mkdir."""
    err = run_refused(capsys, tmp_path, edited(name=name), "name")
    assert words in err


def test_a_name_of_255_bytes_is_allowed(tmp_path):
    scenario = load_scenario(write(tmp_path, edited(name="n" * 255)))
    assert scenario.name == "n" * 255


# --- refusals that named the wrong field -----------------------------------------------------


def test_mujoco_refusals_name_the_real_field(tmp_path, capsys):
    """The plant's own checks (inertia share of the wheel parts, physics step) said `plant`."""
    data = edited(plant="mujoco", vehicle__overrides={"yaw_inertia_kgm2": 0.05})
    run_refused(capsys, tmp_path, data, "vehicle.overrides.yaw_inertia_kgm2")
    data = edited(plant="mujoco", simulation__physics_dt_s=0.02, simulation__control_dt_s=0.02)
    run_refused(capsys, tmp_path, data, "simulation.physics_dt_s")


# --- a changed vehicle says so ---------------------------------------------------------------


def test_overridden_vehicle_is_named_modified(tmp_path, capsys):
    assert resolve_vehicle("concic3", {"mass_kg": 160.0}).name == "concic3 (modified)"
    # overrides that change nothing, or that name the vehicle, keep the given name
    same = resolve_vehicle("concic3", {"mass_kg": PRESETS["concic3"].mass_kg})
    assert same.name == "concic3"
    assert resolve_vehicle("concic3", {"mass_kg": 160.0, "name": "heavy"}).name == "heavy"
    path = write(tmp_path, edited(vehicle__overrides={"mass_kg": 160.0}))
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--json", "--no-figures"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["vehicle"] == "concic3 (modified)"
