"""Scenario files: every refusal names file, field and what is allowed; shipped files run.

The refusals are checked through ``load_scenario`` here and through the CLI
(exit 2, nothing written) in test_cli_run.py.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from concic.errors import InputError
from concic.runner import run_scenario
from concic.scenario import apply_overrides, dumps_toml, load_scenario, scenario_from_mapping
from concic.vehicles import PRESETS, Layout

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "scenarios").rglob("*.toml"))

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
}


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
    # and it moves forward at about the asked speed (the speed loop settles within 0.3 s)
    v0 = short.initial.speed_mps or result.speed_ref_mps[0]
    assert result.travelled_m == pytest.approx(0.3 * v0, rel=0.25)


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
