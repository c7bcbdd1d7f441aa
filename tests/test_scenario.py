"""Scenario files: every refusal names file, field and what is allowed; shipped files run.

The refusals are checked through ``load_scenario`` here and through the CLI
(exit 2, nothing written) in test_cli_run.py.
"""

from __future__ import annotations

import copy
import inspect
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from concic.core.errors import InputError
from concic.plants.analytic.plant import AnalyticPlant
from concic.run.runner import run_scenario
from concic.run.scenario import apply_overrides, dumps_toml, load_scenario, scenario_from_mapping
from concic.vehicles import PRESETS, Layout

ROOT = Path(__file__).resolve().parents[1]
# the analytic plants' speed loop (both poles at -w), the default the runner uses
SPEED_LOOP_BANDWIDTH_RADPS = (
    inspect.signature(AnalyticPlant.__init__).parameters["speed_loop_bandwidth_radps"].default
)
# scenarios/sweeps/ holds sweep files, not scenarios (tests/test_sweep.py checks them)
SHIPPED = sorted(p for p in (ROOT / "scenarios").rglob("*.toml") if p.parent.name != "sweeps")

BASE = {
    "name": "base",
    "plant": "nonlinear2",
    "vehicle": {"preset": "concic3"},
    "path": {"shape": "line", "length_m": 10.0},
    "speed": {"speed_mps": 1.0},
    "initial": {"offset_m": 0.1},
    "controller": {"name": "proportional"},
    "simulation": {"duration_s": 1.0, "physics_dt_s": 0.001, "control_dt_s": 0.01},
}


def write(tmp_path: Path, data: dict, name: str = "case.toml") -> Path:
    path = tmp_path / name
    path.write_text(dumps_toml(data))
    return path


def edited(**changes) -> dict:
    """BASE with dotted-key changes; a value of ``None`` deletes the key."""
    data = copy.deepcopy(BASE)
    for key, value in changes.items():
        *parents, leaf = key.split("__")
        node = data
        for part in parents:
            node = node.setdefault(part, {})
        if value is None:
            node.pop(leaf, None)
        else:
            node[leaf] = value
    return data


# (changes, field named in the error, words the allowed-part must contain)
REFUSALS = {
    "unknown top-level field": ({"colour": "red"}, "colour", "allowed: name"),
    "unknown section field": ({"simulation__steps": 5}, "simulation.steps", "allowed:"),
    "unknown plant": ({"plant": "warp_drive"}, "plant", "mujoco"),
    "unknown speed mode": ({"speed__mode": "fast"}, "speed.mode", "constant, profile"),
    "unknown preset": ({"vehicle__preset": "batmobile"}, "vehicle.preset", "concic3"),
    "missing duration": ({"simulation__duration_s": None}, "simulation.duration_s", "missing"),
    "missing controller": ({"controller": None}, "controller", "missing"),
    "wrong type": ({"speed__speed_mps": "fast"}, "speed.speed_mps", "a number"),
    "wrong bool type": ({"simulation__stop_at_path_end": 1}, "simulation.stop_at_path_end", "true"),
    "out of range": ({"simulation__physics_dt_s": 0.5}, "simulation.physics_dt_s", "<= 0.05"),
    "negative duration": ({"simulation__duration_s": -1.0}, "simulation.duration_s", "> 0"),
    "control step not a multiple": (
        {"simulation__control_dt_s": 0.0025},
        "simulation.control_dt_s",
        "whole multiple",
    ),
    "delay not a multiple": (
        {"disturbances": {"measurement_delay_s": 0.015}},
        "disturbances.measurement_delay_s",
        "whole multiple",
    ),
    "unknown controller": ({"controller__name": "telepathy"}, "controller.name", "proportional"),
    "unknown controller parameter": (
        {"controller__params": {"k_offset": 1.0}},
        "controller.params.k_offset",
        "k_offset_rad_per_m",
    ),
    "controller out of range": (
        {"controller__params": {"k_heading": -1.0}},
        "controller.params.k_heading",
        ">= 0",
    ),
    "path tighter than the vehicle turns": (
        {"path": {"shape": "circle", "radius_m": 0.3}},
        "path",
        "radii >=",
    ),
    "speed above the vehicle's maximum": ({"speed__speed_mps": 5.0}, "speed.speed_mps", "<= "),
    "steering law on a diffdrive vehicle": (
        {"vehicle__preset": "diffdrive", "plant": "kinematic"},
        "controller.name",
        "cannot drive this vehicle: needs a double_steer",
    ),
    "bad path field": ({"path__length_m": 0.0}, "path.length_m", "> 0"),
    "a start already past the offset bound": (
        {"initial__offset_m": 0.5, "simulation__max_offset_m": 0.3},
        "initial.offset_m",
        "within simulation.max_offset_m",
    ),
}


def test_an_override_of_a_vehicle_file_is_the_scenarios_refusal(tmp_path: Path) -> None:
    """The vehicle file holds a good mass; the scenario's override of it is the bad value, so
    the scenario (and its overrides field) is named, not the file; a bad value in the file
    itself is still the file's."""
    vehicle = tmp_path / "agv.toml"
    vehicle.write_text('base = "concic3"\nmass_kg = 600.0\n')
    data = edited(vehicle={"file": "agv.toml", "overrides": {"mass_kg": -3.0}})
    path = write(tmp_path, data)
    with pytest.raises(InputError) as info:
        load_scenario(path)
    assert str(info.value).startswith(str(path)) and info.value.field == "vehicle.overrides.mass_kg"
    vehicle.write_text('base = "concic3"\nmass_kg = -600.0\n')
    path = write(tmp_path, edited(vehicle={"file": "agv.toml"}))
    with pytest.raises(InputError) as info:
        load_scenario(path)
    assert info.value.source == str(vehicle) and info.value.field == "mass_kg"


@pytest.mark.parametrize("case", sorted(REFUSALS))
def test_refusal_names_file_field_and_allowed(tmp_path: Path, case: str) -> None:
    changes, field, allowed = REFUSALS[case]
    path = write(tmp_path, edited(**changes))
    with pytest.raises(InputError) as info:
        load_scenario(path)
    err = info.value
    text = str(err)
    assert "\n" not in text
    assert text.startswith(str(path)), text
    assert err.field == field, text
    assert allowed.lower() in err.message.lower(), text


def test_base_case_is_valid(tmp_path: Path) -> None:
    """The refusal cases differ from a valid file only by the change they name."""
    scenario = load_scenario(write(tmp_path, BASE))
    assert scenario.simulation.steps_per_control == 10


def test_min_turning_radius_boundary(tmp_path: Path) -> None:
    """A circle just above the vehicle's minimum radius passes, just below is refused."""
    r_min = PRESETS["concic3"].min_turning_radius_m
    # kinematic closed form for double steering at full counter-phase lock
    v = PRESETS["concic3"]
    expected = math.hypot(
        v.wheelbase_m / (2 * math.tan(v.max_steer_rad)), 0.5 * (v.cg_to_front_m - v.cg_to_rear_m)
    )
    assert r_min == pytest.approx(expected)
    ok = edited(path={"shape": "circle", "radius_m": 1.02 * r_min})
    load_scenario(write(tmp_path, ok))
    bad = edited(path={"shape": "circle", "radius_m": 0.98 * r_min})
    with pytest.raises(InputError, match="minimum turning radius"):
        load_scenario(write(tmp_path, bad))


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    with pytest.raises(InputError) as info:
        load_scenario(broken)
    assert info.value.field == "toml"
    with pytest.raises(InputError) as info:
        load_scenario(tmp_path / "absent.toml")
    assert "no such scenario file" in str(info.value)


def test_set_overrides_are_typed_and_nested(tmp_path: Path) -> None:
    path = write(tmp_path, BASE)
    scenario = load_scenario(
        path,
        [
            "speed.speed_mps=1.5",
            "controller.params.k_heading=0.8",
            "simulation.stop_at_path_end=false",
            "initial.heading_error_deg=-10",
        ],
    )
    assert scenario.speed.speed_mps == 1.5
    assert scenario.controller.params["k_heading"] == 0.8
    assert scenario.simulation.stop_at_path_end is False
    assert scenario.initial.heading_error_rad == pytest.approx(math.radians(-10.0))
    with pytest.raises(InputError) as info:
        load_scenario(path, ["speed.speed_mps"])
    assert info.value.source == "--set"
    # an override is validated like the file
    with pytest.raises(InputError) as info:
        load_scenario(path, ["simulation.physics_dt_s=1.0"])
    assert info.value.field == "simulation.physics_dt_s"


def test_setting_a_vehicle_file_replaces_the_preset_and_back(tmp_path: Path) -> None:
    vehicle = tmp_path / "agv.toml"
    vehicle.write_text('base = "concic3"\nmass_kg = 600.0\n')
    path = write(tmp_path, BASE)  # a preset
    from_file = load_scenario(path, (f"vehicle.file={vehicle}",))
    assert from_file.vehicle.mass_kg == 600.0 and from_file.vehicle_spec.preset is None
    back = load_scenario(path, (f"vehicle.file={vehicle}", "vehicle.preset=tricycle"))
    assert back.vehicle == PRESETS["tricycle"] and back.vehicle_spec.file is None


def test_apply_overrides_does_not_touch_its_input() -> None:
    data = copy.deepcopy(BASE)
    out = apply_overrides(data, ["speed.speed_mps=2"])
    assert data == BASE and out["speed"]["speed_mps"] == 2


def test_resolved_toml_gives_the_same_scenario(tmp_path: Path) -> None:
    """The resolved scenario.toml a run writes must rebuild the scenario it ran."""
    data = edited(
        disturbances={
            "pulses": [{"start_s": 0.5, "duration_s": 0.1, "force_n": 50.0}],
            "offset_noise_std_m": 0.01,
        },
        speed={"mode": "profile", "points": [[0.0, 0.5], [2.0, 1.0]]},
        controller={"name": "nonlinear", "params": {"g": 0.7}},
    )
    scenario = load_scenario(write(tmp_path, data))
    again = scenario_from_mapping(tomllib.loads(scenario.to_toml()), "resolved.toml")
    assert again.to_dict() == scenario.to_dict()
    assert again.disturbances == scenario.disturbances
    assert again.vehicle == scenario.vehicle


def test_scenario_is_frozen(tmp_path: Path) -> None:
    scenario = load_scenario(write(tmp_path, BASE))
    with pytest.raises(AttributeError):
        scenario.seed = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        scenario.controller.params["k_heading"] = 3.0  # type: ignore[index]


# --- shipped scenarios -----------------------------------------------------------------


def test_every_named_case_is_shipped() -> None:
    names = {p.stem for p in SHIPPED} | {p.parent.name for p in SHIPPED}
    for wanted in (
        "fig7_7_nonlinear",
        "fig7_7_proportional",
        "g_sweep",
        "straight_lateral_pulse",
        "circle",
        "double_lane_change",
        "figure_eight",
        "spiral_speed_regulation",
        "double_vs_front",
        "diffdrive_composite",
        "concic3_demo",
    ):
        assert wanted in names, wanted
    sweep = sorted(
        load_scenario(p).controller.params["g"] for p in SHIPPED if p.parent.name == "g_sweep"
    )
    assert sweep[0] == 0.3 and sweep[-1] == 2.0 and len(sweep) >= 4


def _analytic_plant(path: Path) -> str:
    scenario = load_scenario(path)
    if scenario.plant != "mujoco":
        return scenario.plant
    return "kinematic" if scenario.vehicle.layout is Layout.DIFFDRIVE else "nonlinear3"


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: str(p.relative_to(ROOT / "scenarios")))
def test_shipped_scenario_validates_and_runs_briefly(path: Path) -> None:
    scenario = load_scenario(path)  # as shipped, on its own plant
    assert scenario.description, "each shipped scenario says what it reproduces"
    plant = _analytic_plant(path)
    short = load_scenario(path, ["simulation.duration_s=0.3"], plant=plant)
    result = run_scenario(short)
    assert result.status == "completed", result.reason
    assert result.end_time_s == pytest.approx(0.3)
    # the run starts where the file says, on the path at s = 0
    assert result.offset_m[0] == pytest.approx(short.initial.offset_m, abs=1e-9)
    assert result.heading_error_rad[0] == pytest.approx(short.initial.heading_error_rad, abs=1e-9)
    assert np.all(np.isfinite(result.signals))
    # it moves forward as the asked speed says: see _expected_distance_check
    _expected_distance_check(short, result)


def _expected_distance_check(scenario, result) -> None:
    """Distance along the path, from the speed reference and the start transient.

    * Frenet kinematics of the CG: s' = (V_u cos e_theta - V_w sin e_theta) / (1 - kappa e_d);
      its integral over the logged state is the arc length the run reports (a 1 ms
      trapezoid: to 1e-5; measured 1e-6).
    * The forward speed: with the speed loop's feed-forward cancelling rolling resistance,
      V_u' = k_p E + k_i int E + d with E = V_ref - V_u and the remaining acceleration
      d = V_w Omega - sum F_y sin(delta) / M (equations.md's longitudinal equation). Both
      loop poles at -w (k_p = 2 w, k_i = w^2) give E(s) = -D(s) s / (s + w)^2, so
      int_0^T E dt = -int_0^T d(t) (T - t) e^(-w (T - t)) dt: the start transient, the
      speed the steering's tyre forces take while the loop catches up (up to 5 % of the
      distance at g = 1.5, 0.015 m). Allowed: 5 % of it (load transfer and roll change the
      rolling resistance the feed-forward cancels; measured under 1.7 %) + 2e-5 m. The
      kinematic differential drive has no tyre forces and holds the speed exactly.
    """
    t = result.time_s
    sig = result.signal
    v_u, v_w, th, ed = (
        sig("forward_speed_mps"),
        sig("lateral_speed_mps"),
        result.heading_error_rad,
        result.offset_m,
    )
    s_dot = (v_u * np.cos(th) - v_w * np.sin(th)) / (1.0 - result.curvature_per_m * ed)
    assert result.travelled_m == pytest.approx(float(np.trapezoid(s_dot, t)), rel=1e-5)
    # the reference is held over each control step
    asked_m = float(np.sum(result.speed_ref_mps) * scenario.simulation.control_dt_s)
    if "lateral_force_n/front" in result.signal_names:
        mass = scenario.vehicle.mass_kg
        drag = sig("lateral_force_n/front") * np.sin(sig("front_steer_rad"))
        drag = drag + sig("lateral_force_n/rear") * np.sin(sig("rear_steer_rad"))
        d = v_w * sig("yaw_rate_radps") - drag / mass
        w = SPEED_LOOP_BANDWIDTH_RADPS
        lag = t[-1] - t
        transient_m = float(np.trapezoid(d * lag * np.exp(-w * lag), t))
    else:
        transient_m = 0.0
    driven_m = float(np.trapezoid(v_u, t))
    assert driven_m == pytest.approx(asked_m + transient_m, abs=0.05 * abs(transient_m) + 2e-5)


def _sign_changes(e: np.ndarray, floor_m: float = 1e-3) -> int:
    s = np.sign(e[np.abs(e) > floor_m])
    return int(np.sum(s[1:] != s[:-1]))


def test_thesis_scenarios_reproduce_the_thesis_findings() -> None:
    """Section 7.2.3: the nonlinear law beats the proportional one (figure 7.7), and for
    g > 1.5 the response becomes oscillatory."""
    scen = ROOT / "scenarios"
    nonlinear = run_scenario(scen / "fig7_7_nonlinear.toml")
    proportional = run_scenario(scen / "fig7_7_proportional.toml")
    for r in (nonlinear, proportional):
        assert r.scenario.initial.offset_m == 0.2
        assert r.scenario.initial.heading_error_rad == pytest.approx(math.pi / 8)
        assert r.scenario.speed.speed_mps == 1.0

    def iae(r) -> float:
        return float(np.trapezoid(np.abs(r.offset_m), r.time_s))

    assert iae(nonlinear) < iae(proportional)
    assert nonlinear.summary["overshoot_m"] < proportional.summary["overshoot_m"]
    hunting = run_scenario(scen / "g_sweep" / "g2.0.toml")
    assert _sign_changes(hunting.offset_m) >= 2
    assert hunting.summary["settling_time_2cm_s"] is None
    assert _sign_changes(nonlinear.offset_m) <= 1
