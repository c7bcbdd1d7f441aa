"""Reference vehicles: the derived numbers vehicles.md states, files and overrides.

Expected numbers come from vehicles.md (the spec) or from closed forms
written out here, never from the code under test.
"""

from __future__ import annotations

import math

import pytest

from concic.core.errors import InputError
from concic.core.units import GRAVITY_MPS2
from concic.vehicles import (
    PRESETS,
    Layout,
    load_vehicle_file,
    resolve_vehicle,
    vehicle_from_mapping,
)


def test_five_presets_and_concic3_labelled_assumed():
    assert set(PRESETS) == {"concic3", "tricycle", "diffdrive", "car_us", "car_os"}
    assert PRESETS["concic3"].assumed
    assert "ASSUMED" in PRESETS["concic3"].note
    assert not PRESETS["car_us"].assumed


def test_concic3_values_of_vehicles_md():
    v = PRESETS["concic3"]
    assert v.layout is Layout.DOUBLE_STEER
    assert (v.mass_kg, v.sprung_mass_kg, v.yaw_inertia_kgm2) == (150.0, 120.0, 18.0)
    assert v.roll_inertia_kgm2 == 9.22
    assert (v.cg_to_front_m, v.cg_to_rear_m, v.wheelbase_m) == (0.38, 0.42, pytest.approx(0.80))
    assert v.cornering_stiffness_front_n_per_rad == v.cornering_stiffness_rear_n_per_rad == 3500.0
    assert (v.roll_stiffness_nm_per_rad, v.roll_damping_nms_per_rad) == (3400.0, 70.0)
    assert v.steer_lag_s == 0.1
    # the rest of vehicles.md's table, which the MuJoCo model and the plants are built from
    assert (v.roll_arm_m, v.cg_height_m, v.half_track_m, v.caster_x_m) == (0.12, 0.30, 0.30, 0.0)
    assert (v.wheel_radius_m, v.wheel_inertia_kgm2) == (0.075, 0.0056)
    assert (v.caster_wheel_radius_m, v.caster_trail_m, v.rolling_resistance) == (0.05, 0.03, 0.015)
    assert v.max_steer_rad == pytest.approx(math.radians(45.0), abs=1e-3)  # 0.785 in the file
    assert (v.body_length_m, v.body_width_m, v.body_height_m) == (1.0, 0.65, 0.5)
    assert (v.nominal_speed_mps, v.max_speed_mps) == (1.0, 2.0)


def test_diffdrive_and_car_values_of_vehicles_md():
    dd = PRESETS["diffdrive"]
    assert (dd.mass_kg, dd.yaw_inertia_kgm2, dd.wheel_radius_m) == (150.0, 18.0, 0.075)
    drive = [w for w in dd.wheels() if not w.caster]
    assert [w.cornering_stiffness_n_per_rad for w in drive] == [3500.0, 3500.0]
    assert sorted((w.x_m, w.y_m) for w in dd.wheels() if w.caster) == [(-0.4, 0.0), (0.4, 0.0)]
    for name, c_f, c_r in (("car_us", 110_000.0, 120_000.0), ("car_os", 145_000.0, 85_000.0)):
        v = PRESETS[name]
        assert (v.mass_kg, v.yaw_inertia_kgm2, v.cg_to_front_m, v.cg_to_rear_m) == (
            1500.0,
            2500.0,
            1.1,
            1.6,
        )
        assert (2 * v.half_track_m, v.wheel_radius_m) == (1.5, 0.3)
        assert (v.cornering_stiffness_front_n_per_rad, v.cornering_stiffness_rear_n_per_rad) == (
            c_f,
            c_r,
        )
        assert (v.sprung_mass_kg, v.roll_arm_m, v.roll_inertia_kgm2) == (1350.0, 0.45, 450.0)
        assert (v.roll_stiffness_nm_per_rad, v.roll_damping_nms_per_rad) == (60_000.0, 4_000.0)


def test_roll_number_concic3_is_0150():
    v = PRESETS["concic3"]
    assert round(v.roll_number, 3) == 0.150
    # N_roll = M_s^2 h^2 / (I_x M) (5.17), written out, and vehicles.md's 0.1499.
    assert v.roll_number == pytest.approx(120.0**2 * 0.12**2 / (9.22 * 150.0), rel=1e-12)
    assert round(v.roll_number, 4) == 0.1499


def test_car_roll_number_about_055():
    """vehicles.md says about 0.55; (5.17) with its car numbers gives 1350^2 0.45^2 / (450 1500)."""
    for name in ("car_us", "car_os"):
        v = PRESETS[name]
        assert v.roll_number == pytest.approx(1350.0**2 * 0.45**2 / (450.0 * 1500.0), rel=1e-12)
        assert v.roll_number == pytest.approx(0.55, abs=0.01)


def test_car_us_understeers_characteristic_speed():
    v = PRESETS["car_us"]
    assert v.steer_class == "understeer"
    assert v.stability_factor_s2_per_m2 == pytest.approx(1.107e-3, rel=1e-3)
    assert v.characteristic_speed_mps == pytest.approx(30.06, abs=0.005)
    assert v.critical_speed_mps is None


def test_car_os_oversteers_critical_speed():
    v = PRESETS["car_os"]
    assert v.steer_class == "oversteer"
    assert v.stability_factor_s2_per_m2 == pytest.approx(-3.92e-4, rel=2e-3)
    assert v.critical_speed_mps == pytest.approx(50.5, abs=0.05)
    assert v.characteristic_speed_mps is None


def test_concic3_mild_understeer():
    v = PRESETS["concic3"]
    assert v.steer_class == "understeer"
    assert v.stability_factor_s2_per_m2 == pytest.approx(2.68e-3, rel=2e-3)


def test_neutral_steer_has_no_special_speed():
    # a C_f = b C_r: move the CG to mid-wheelbase with equal stiffness.
    v = PRESETS["concic3"].replace(cg_to_front_m=0.40, cg_to_rear_m=0.40)
    assert v.steer_class == "neutral"
    assert v.characteristic_speed_mps is None and v.critical_speed_mps is None


def test_tricycle_and_diffdrive_geometry():
    tri = PRESETS["tricycle"]
    rear = [w for w in tri.wheels() if w.x_m < 0]
    assert [w.y_m for w in rear] == [0.25, -0.25]
    assert sum(w.cornering_stiffness_n_per_rad for w in rear) == 7000.0
    assert tri.steered_axles == ("front",)
    dd = PRESETS["diffdrive"]
    drive = [w for w in dd.wheels() if w.driven]
    assert [(w.x_m, w.y_m) for w in drive] == [(0.0, 0.30), (0.0, -0.30)]
    assert dd.steered_axles == ()


def test_min_turning_radius_front_steer_closed_form():
    v = PRESETS["car_us"]
    # CG of a front-steered bicycle: sqrt(b^2 + (L / tan delta_max)^2).
    expected = math.hypot(1.6, 2.7 / math.tan(0.6))
    assert v.min_turning_radius_m == pytest.approx(expected)


def test_base_plus_overrides_file(tmp_path):
    f = tmp_path / "agv.toml"
    f.write_text('name = "agv"\nbase = "concic3"\nmass_kg = 180.0\n')
    v = load_vehicle_file(f)
    assert v.mass_kg == 180.0
    assert v.yaw_inertia_kgm2 == PRESETS["concic3"].yaw_inertia_kgm2
    assert not v.assumed  # a user's file is not the assumed preset
    assert resolve_vehicle(str(f)) == v


def test_full_file_without_base(tmp_path):
    base = PRESETS["car_us"].to_dict()
    lines = []
    for key, value in base.items():
        lines.append(f"{key} = {value!r}".replace("'", '"').replace("True", "true"))
    text = "\n".join(lines).replace("False", "false")
    f = tmp_path / "full.toml"
    f.write_text(text + "\n")
    assert load_vehicle_file(f) == PRESETS["car_us"]


def test_integer_values_accepted_as_floats():
    v = vehicle_from_mapping({"base": "concic3", "mass_kg": 160}, "x.toml")
    assert v.mass_kg == 160.0 and isinstance(v.mass_kg, float)


def test_roll_stiffness_must_exceed_gravity_moment():
    v = PRESETS["concic3"]
    gravity_moment = v.sprung_mass_kg * GRAVITY_MPS2 * v.roll_arm_m
    with pytest.raises(InputError) as err:
        v.replace(roll_stiffness_nm_per_rad=gravity_moment)
    assert err.value.field == "roll_stiffness_nm_per_rad"
    v.replace(roll_stiffness_nm_per_rad=gravity_moment * 1.01)  # just above is a valid vehicle


def test_roll_inertia_about_the_roll_axis_must_exceed_the_sprung_mass_share():
    """I_x about the roll axis = the sprung body's own inertia + M_s h^2 (parallel axes)."""
    v = PRESETS["car_us"]
    about_axis = v.sprung_mass_kg * v.roll_arm_m**2
    with pytest.raises(InputError) as err:
        v.replace(roll_inertia_kgm2=about_axis)
    assert err.value.field == "roll_inertia_kgm2" and "M_s h^2" in err.value.message
    v.replace(roll_inertia_kgm2=about_axis * 1.01)  # just above is a valid vehicle
    # a higher roll centre arm makes the preset's own inertia too small
    with pytest.raises(InputError):
        PRESETS["concic3"].replace(cg_height_m=1.5, roll_arm_m=1.2, roll_stiffness_nm_per_rad=3e3)


def test_overrides_are_validated():
    with pytest.raises(InputError) as err:
        resolve_vehicle("concic3", {"mass_kg": -1.0})
    assert err.value.field == "mass_kg"
    with pytest.raises(InputError) as err:
        resolve_vehicle("concic3", {"mass": 1.0})
    assert err.value.field == "mass"
    assert resolve_vehicle("concic3", {"mass_kg": 151.0}).mass_kg == 151.0
