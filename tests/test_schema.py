"""The one schema: one wording for every file kind, tomli-w round trips, the JSON Schema,
``concic controllers`` and the generated reference in docs/ kept current."""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from pathlib import Path

import pytest
from test_scenario import BASE, edited, write

from concic.cli import main
from concic.cli.docs import DOCS_DIR, stale
from concic.controllers import REGISTRY, resolve_controller
from concic.core.errors import InputError
from concic.core.schema import FieldSpec, dumps_toml, unit_of
from concic.paths import make_path
from concic.run.file_schema import scenario_model
from concic.run.reference import DOCS
from concic.run.scenario import load_scenario
from concic.vehicles import vehicle_from_mapping
from concic.vehicles.vehicle import Vehicle, vehicle_fields

ROOT = Path(__file__).resolve().parents[1]

# "must be <allowed>, got <value>": the one wording, whatever the file kind
RANGE_WORDING = re.compile(
    r"^must be a finite number (>=?|<=?) [-0-9.e+]+( and <=? [-0-9.e+]+)?, got -1\.0$"
)


def test_one_range_wording_for_vehicle_scenario_path_and_controller(tmp_path):
    messages = []
    with pytest.raises(InputError) as info:
        vehicle_from_mapping({"base": "concic3", "mass_kg": -1.0}, "v.toml")
    messages.append(info.value.message)
    with pytest.raises(InputError) as info:
        load_scenario(write(tmp_path, edited(simulation__duration_s=-1.0)))
    messages.append(info.value.message)
    with pytest.raises(InputError) as info:
        make_path({"shape": "circle", "radius_m": -1.0}, "s.toml")
    messages.append(info.value.message)
    with pytest.raises(InputError) as info:
        resolve_controller("nonlinear", {"g": -1.0})
    messages.append(info.value.message)
    for message in messages:
        assert RANGE_WORDING.match(message), message
    # a wrong type says what was given and what is allowed, the same way everywhere
    with pytest.raises(InputError) as a:
        vehicle_from_mapping({"base": "concic3", "mass_kg": "heavy"}, "v.toml")
    with pytest.raises(InputError) as b:
        resolve_controller("nonlinear", {"g": "heavy"})
    for err in (a.value, b.value):
        assert err.message.startswith("must be a number, got str 'heavy'; allowed: a finite")


def test_toml_round_trips_strings_with_control_characters(tmp_path):
    """The old writer escaped only backslash, quote and newline: a tab was fine but \\x01,
    \\x7f or a carriage return gave TOML that tomllib refuses."""
    text = 'tab\there, cr\r, bell\x07, del\x7f, unit sep\x1f, quote " and \\ and \u2028 é'
    data = copy_with_description(text)
    back = tomllib.loads(dumps_toml(data))
    assert back["description"] == text
    path = tmp_path / "ctrl.toml"
    path.write_text(dumps_toml(data), encoding="utf-8")
    scenario = load_scenario(path)
    assert scenario.description == text
    assert tomllib.loads(scenario.to_toml())["description"] == text


def copy_with_description(text: str) -> dict:
    data = json.loads(json.dumps(BASE))
    data["description"] = text
    return data


def test_units_come_from_the_name():
    assert [unit_of(n) for n in ("mass_kg", "speed_mps", "k_per_s", "yaw_inertia_kgm2")] == [
        "kg",
        "m/s",
        "1/s",
        "kg m^2",
    ]
    assert unit_of("roll_damping_nms_per_rad") == "N m s/rad" and unit_of("cycles") == ""


def test_a_field_added_in_the_older_style_is_checked_and_documented():
    """Another module may add a Vehicle field as a plain dataclass field with a _RANGES entry;
    the schema derives its check from that (made here on a subclass, not the real Vehicle)."""
    from concic.core.schema import field_specs, model_for, validate

    @dataclasses.dataclass(frozen=True)
    class Extra:
        grip_scale: float = 1.0

    fallback = {"grip_scale": FieldSpec("number", 1.0, 0.0, 2.0, low_inclusive=False)}
    specs = field_specs(Extra, fallback)
    model = model_for("Extra", specs)
    assert validate(model, {"grip_scale": 1.5}, "x", specs=specs) == {"grip_scale": 1.5}
    with pytest.raises(InputError) as info:
        validate(model, {"grip_scale": 0.0}, "x", specs=specs)
    assert info.value.message == "must be a finite number > 0 and <= 2, got 0.0"


def test_every_vehicle_field_is_declared_with_a_meaning():
    names = [f.name for f in dataclasses.fields(Vehicle)]
    specs = vehicle_fields()
    assert list(specs) == names
    assert all(specs[n].doc for n in names), [n for n in names if not specs[n].doc]


# --- JSON Schema -------------------------------------------------------------------------


def test_schema_command_prints_json_schema(capsys):
    assert main(["schema", "vehicle"]) == 0
    schema = json.loads(capsys.readouterr().out)
    mass = schema["properties"]["mass_kg"]
    assert mass["unit"] == "kg" and "total mass" in mass["description"]
    assert mass["exclusiveMinimum"] == 0.0 and mass["type"] == "number"  # TOML has no null
    assert schema["additionalProperties"] is False
    assert main(["schema", "scenario"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert {"vehicle", "path", "controller", "simulation"} <= set(schema["required"])


def test_shipped_scenarios_fit_the_scenario_schema_and_mutations_do_not():
    model = scenario_model()
    # scenarios/sweeps/ holds sweep files (concic sweep), not scenarios
    files = sorted(f for f in (ROOT / "scenarios").rglob("*.toml") if "sweeps" not in f.parts)
    assert files
    for f in files:
        model.model_validate(tomllib.loads(f.read_text()))
    data = tomllib.loads(files[0].read_text())
    for change in (
        {"colour": "red"},
        {"path": {"shape": "hexagon"}},
        {"simulation": {"duration_s": -1.0}},
        {"plant": ["mujoco"]},
    ):
        with pytest.raises(ValueError):
            model.model_validate({**data, **change})


# --- concic controllers ------------------------------------------------------------------


def test_controllers_lists_the_registry_and_one_controllers_parameters(capsys):
    assert main(["controllers", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)
    assert list(listed) == list(REGISTRY) and all(listed.values())
    assert main(["controllers", "nonlinear", "--json"]) == 0
    params = json.loads(capsys.readouterr().out)["params"]
    # the thesis's settings (7.15): g = 0.6, K_1 = K_2 = 1
    expected = {"g": 0.6, "k_1": 1.0, "k_2": 1.0, "gain_guard": None}  # thesis defaults + guard
    assert {k: p["default"] for k, p in params.items()} == expected
    assert params["g"]["allowed"] == "a finite number >= 0"
    assert main(["controllers", "telepathy"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and ": name: unknown controller" in err


# --- generated reference -----------------------------------------------------------------


def test_committed_docs_match_a_fresh_generation():
    assert stale() == [], "run: python -m concic.cli.docs --write"


def test_docs_check_catches_a_stale_file(tmp_path):
    for name, render in DOCS.items():
        (tmp_path / name).write_text(render(), encoding="utf-8")
    assert stale(tmp_path) == []
    text = (tmp_path / "vehicles.md").read_text()
    (tmp_path / "vehicles.md").write_text(text.replace("total mass M", "total mass"))
    assert stale(tmp_path) == ["vehicles.md"]


def test_docs_name_every_field_with_unit_default_and_range():
    vehicles = (DOCS_DIR / "vehicles.md").read_text()
    for name, fs in vehicle_fields().items():
        row = next(line for line in vehicles.splitlines() if line.startswith(f"| `{name}` |"))
        assert fs.allowed() in row and fs.doc in row
    scenarios = (DOCS_DIR / "scenarios.md").read_text()
    for key in ("physics_dt_s", "radius_m", "end_curvature_per_m", "measurement_delay_s"):
        assert f"| `{key}` |" in scenarios
    controllers = (DOCS_DIR / "controllers.md").read_text()
    assert all(f"## `{name}`" in controllers for name in REGISTRY)
