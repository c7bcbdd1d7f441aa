"""``concic vehicles`` / ``concic vehicle show``: listing, and every refusal of a bad file.

A refusal must be exactly one line on stderr naming the file and the field,
exit code 2, no traceback (vehicles.md, "Vehicle files").
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from concic import cli
from concic.core.units import GRAVITY_MPS2
from concic.vehicles import PRESETS


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = cli.main(list(argv))
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_vehicles_json_lists_all_five_presets(capsys):
    code, out, _ = _run(capsys, "vehicles", "--json")
    assert code == 0
    data = json.loads(out)
    assert set(data) == {"concic3", "tricycle", "diffdrive", "car_us", "car_os"}
    assert data["car_us"]["derived"]["steer_class"] == "understeer"
    assert data["concic3"]["assumed"] is True


def test_vehicles_table_marks_assumed(capsys):
    code, out, _ = _run(capsys, "vehicles")
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 5
    assert "ASSUMED" in next(line for line in lines if line.startswith("concic3"))


def test_vehicle_show_preset_and_file(capsys, tmp_path):
    code, out, _ = _run(capsys, "vehicle", "show", "car_os", "--json")
    assert code == 0
    assert json.loads(out)["derived"]["critical_speed_mps"] == pytest.approx(50.5, abs=0.05)
    f = tmp_path / "ok.toml"
    f.write_text('base = "concic3"\nmass_kg = 170.0\n')
    code, out, _ = _run(capsys, "vehicle", "show", str(f), "--json")
    assert code == 0
    assert json.loads(out)["mass_kg"] == 170.0


_GRAVITY_MOMENT = 120.0 * GRAVITY_MPS2 * 0.12  # concic3's M_s g h

# (case id, file text, field the message must name)
_BAD_FILES = [
    ("unknown_field", 'base = "concic3"\nmass = 150.0\n', "mass"),
    ("wrong_type_string", 'base = "concic3"\nmass_kg = "heavy"\n', "mass_kg"),
    ("wrong_type_bool", 'base = "concic3"\nmass_kg = true\n', "mass_kg"),
    ("wrong_type_array", 'base = "concic3"\nyaw_inertia_kgm2 = [1.0]\n', "yaw_inertia_kgm2"),
    ("wrong_type_name", 'base = "concic3"\nname = 3\n', "name"),
    ("wrong_type_assumed", 'base = "concic3"\nassumed = 1\n', "assumed"),
    ("mass_not_positive", 'base = "concic3"\nmass_kg = 0.0\n', "mass_kg"),
    ("mass_nan", 'base = "concic3"\nmass_kg = nan\n', "mass_kg"),
    ("mass_inf", 'base = "concic3"\nmass_kg = inf\n', "mass_kg"),
    ("inertia_negative", 'base = "concic3"\nyaw_inertia_kgm2 = -1.0\n', "yaw_inertia_kgm2"),
    ("roll_inertia_zero", 'base = "concic3"\nroll_inertia_kgm2 = 0\n', "roll_inertia_kgm2"),
    ("a_not_positive", 'base = "concic3"\ncg_to_front_m = 0.0\n', "cg_to_front_m"),
    ("b_negative", 'base = "concic3"\ncg_to_rear_m = -0.4\n', "cg_to_rear_m"),
    (
        "stiffness_zero",
        'base = "concic3"\ncornering_stiffness_front_n_per_rad = 0.0\n',
        "cornering_stiffness_front_n_per_rad",
    ),
    ("sprung_above_mass", 'base = "concic3"\nsprung_mass_kg = 151.0\n', "sprung_mass_kg"),
    (
        "roll_stiffness_at_gravity_moment",
        f'base = "concic3"\nroll_stiffness_nm_per_rad = {_GRAVITY_MOMENT!r}\n',
        "roll_stiffness_nm_per_rad",
    ),
    (
        "roll_stiffness_below_gravity_moment",
        'base = "concic3"\nroll_stiffness_nm_per_rad = 100.0\n',
        "roll_stiffness_nm_per_rad",
    ),
    (
        "rolling_resistance_one",
        'base = "concic3"\nrolling_resistance = 1.0\n',
        "rolling_resistance",
    ),
    ("steer_lag_negative", 'base = "concic3"\nsteer_lag_s = -0.1\n', "steer_lag_s"),
    ("steer_limit_right_angle", 'base = "concic3"\nmax_steer_rad = 1.5708\n', "max_steer_rad"),
    (
        "max_below_nominal_speed",
        'base = "concic3"\nmax_speed_mps = 0.5\n',
        "max_speed_mps",
    ),
    ("unknown_layout", 'base = "concic3"\nlayout = "hovercraft"\n', "layout"),
    ("unknown_base", 'base = "concic4"\n', "base"),
    ("base_not_string", "base = 3\n", "base"),
    ("missing_field_without_base", 'name = "x"\nlayout = "car"\nmass_kg = 1.0\n', "sprung_mass_kg"),
    ("not_toml", 'base = "concic3"\nmass_kg = = 1\n', "toml"),
]


@pytest.mark.parametrize(
    ("text", "field"), [c[1:] for c in _BAD_FILES], ids=[c[0] for c in _BAD_FILES]
)
def test_bad_vehicle_file_refused_in_one_line(capsys, tmp_path, text, field):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    code, out, err = _run(capsys, "vehicle", "show", str(f))
    assert code == 2
    assert out == ""
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert str(f) in lines[0]
    assert f": {field}: " in lines[0]
    assert "Traceback" not in err


def test_range_message_names_allowed_range(capsys, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('base = "concic3"\nmass_kg = -2.0\n')
    _, _, err = _run(capsys, "vehicle", "show", str(f))
    assert "> 0" in err and "-2.0" in err


def test_not_utf8_refused(capsys, tmp_path):
    f = tmp_path / "bad.toml"
    f.write_bytes(b'base = "concic3"\nnote = "\xff\xfe"\n')
    code, _, err = _run(capsys, "vehicle", "show", str(f))
    assert code == 2 and len(err.splitlines()) == 1 and str(f) in err


def test_missing_file_refused(capsys, tmp_path):
    f = tmp_path / "nothere.toml"
    code, _, err = _run(capsys, "vehicle", "show", str(f))
    assert code == 2 and len(err.splitlines()) == 1
    assert str(f) in err and ": file: " in err


def test_directory_refused(capsys, tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    code, _, err = _run(capsys, "vehicle", "show", str(d))
    assert code == 2 and len(err.splitlines()) == 1
    assert str(d) in err and ": file: " in err


def test_unknown_preset_name_refused(capsys):
    code, _, err = _run(capsys, "vehicle", "show", "concic9")
    assert code == 2 and len(err.splitlines()) == 1
    assert "concic9" in err and ": vehicle: " in err


def test_refusal_through_the_console_process(tmp_path):
    """The real process: exit status 2 and one stderr line, no traceback."""
    f = tmp_path / "bad.toml"
    f.write_text('base = "concic3"\nsprung_mass_kg = 200.0\n')
    proc = subprocess.run(
        [sys.executable, "-m", "concic.cli", "vehicle", "show", str(f)],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert str(f) in lines[0] and "sprung_mass_kg" in lines[0]


def test_presets_shown_by_name_match_parameters(capsys):
    for name, v in PRESETS.items():
        code, out, _ = _run(capsys, "vehicle", "show", name, "--json")
        assert code == 0
        assert json.loads(out)["mass_kg"] == v.mass_kg
