"""The controller registry: names, module:Class of a user's controller, one-line refusals."""

from __future__ import annotations

import math
import sys
import textwrap

import pytest

from concic.controllers import REGISTRY, controller_class, resolve_controller
from concic.core.errors import InputError
from concic.paths import make_path
from concic.plants import make_plant
from concic.run.scenario import ControllerSpec, check_controller
from concic.vehicles import PRESETS

MINE = ("proportional", "nonlinear", "pure_pursuit", "stanley", "diffdrive", "speed_regulated")

USER_MODULE = '''
from dataclasses import dataclass
from concic.core.types import SteerCommand

@dataclass(frozen=True)
class Gains:
    k: float = 0.5

class HoldLine:
    """A user's controller that steers proportionally to the offset only."""
    Params = Gains

    def __init__(self, params=None):
        self.params = params or Gains()

    def reset(self, vehicle, path):
        self.limit = vehicle.max_steer_rad

    def __call__(self, obs):
        d = -self.params.k * obs.errors.offset_m - obs.errors.heading_error_rad
        return SteerCommand(max(-self.limit, min(self.limit, d)), 0.0, obs.speed_ref_mps)

class NoParams:
    def reset(self, vehicle, path):
        pass

    def __call__(self, obs):
        return SteerCommand(0.0, 0.0, obs.speed_ref_mps)

class NotAController:
    pass

class Broken:
    def __init__(self):
        raise RuntimeError("hardware not found")
'''


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    name = "concic_user_ctrl_test"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(USER_MODULE))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def _one_line(err: InputError) -> None:
    assert "\n" not in str(err)


@pytest.mark.parametrize("name", MINE)
def test_registry_names_resolve_to_controllers_with_default_parameters(name):
    ctrl = resolve_controller(name, {})
    assert callable(ctrl) and callable(ctrl.reset)
    assert type(ctrl) is controller_class(name)
    assert REGISTRY[name].endswith(":" + type(ctrl).__name__)


def test_parameters_reach_the_dataclass():
    ctrl = resolve_controller("nonlinear", {"g": 2.0, "k_2": 0.5})
    assert (ctrl.params.g, ctrl.params.k_1, ctrl.params.k_2) == (2.0, 1.0, 0.5)
    with pytest.raises(AttributeError):  # frozen
        ctrl.params.g = 1.0


def test_unknown_name_lists_what_is_allowed():
    with pytest.raises(InputError) as info:
        resolve_controller("fuzzy_logic", {})
    err = info.value
    _one_line(err)
    assert err.field == "name" and "fuzzy_logic" in err.source
    for name in MINE:
        assert name in err.message
    assert "module:Class" in err.message


@pytest.mark.parametrize(
    "name, params, field, words",
    [
        ("nonlinear", {"g": -0.1}, "params.g", ">= 0"),
        ("nonlinear", {"g": math.nan}, "params.g", "finite"),
        ("nonlinear", {"g": "big"}, "params.g", "finite number"),
        ("nonlinear", {"gain": 1.0}, "params.gain", "allowed: g, k_1, k_2"),
        ("stanley", {"k_per_s": 0.0}, "params.k_per_s", "> 0"),
        ("diffdrive", {"feedforward": 1}, "params.feedforward", "true or false"),
        ("pure_pursuit", {"min_lookahead_m": 0.0}, "params.min_lookahead_m", "> 0"),
    ],
)
def test_bad_parameters_are_refused_in_one_line(name, params, field, words):
    with pytest.raises(InputError) as info:
        resolve_controller(name, params)
    _one_line(info.value)
    assert info.value.field == field and words in info.value.message


def test_a_scenario_names_the_controller_field():
    with pytest.raises(InputError) as info:
        check_controller(ControllerSpec(name="nonlinear", params={"g": -1.0}), "my.toml")
    assert str(info.value).startswith("my.toml: controller.params.g:")
    _one_line(info.value)


def test_user_module_class_runs_closed_loop(user_module):
    from concic.run.closed_loop import simulate

    ctrl = resolve_controller(f"{user_module}:HoldLine", {"k": 1.5})
    assert ctrl.params.k == 1.5
    vehicle = PRESETS["concic3"]
    path = make_path({"shape": "line", "length_m": 20.0}, "test")
    trace = simulate(
        make_plant("kinematic", vehicle, 0.01), ctrl, path, vehicle,
        duration_s=8.0, control_dt_s=0.02, speed_mps=1.0, initial_offset_m=0.2,
    )  # fmt: skip
    assert abs(trace.offset_m[-1]) < 0.01  # the user's law works through the registry
    assert type(resolve_controller(f"{user_module}:NoParams", {})).__name__ == "NoParams"


@pytest.mark.parametrize(
    "target, params, field, words",
    [
        (":HoldLine", {"gain": 1}, "params.gain", "allowed: k"),
        (":NoParams", {"k": 1}, "params.k", "takes no parameters"),
        (":NotAController", {}, "name", "no reset"),
        (":Missing", {}, "name", "has no class 'Missing'"),
        (":Broken", {}, "name", "hardware not found"),
    ],
)
def test_user_classes_are_refused_in_one_line(user_module, target, params, field, words):
    with pytest.raises(InputError) as info:
        resolve_controller(user_module + target, params)
    _one_line(info.value)
    assert info.value.field == field and words in info.value.message


@pytest.mark.parametrize(
    "name, words",
    [
        ("no_such_module_xyz:Ctrl", "cannot import module 'no_such_module_xyz'"),
        ("concic.controllers.base:", "module:Class"),
        ("a:b:c", "module:Class"),
        ("", "non-empty"),
    ],
)
def test_bad_module_class_names(name, words):
    with pytest.raises(InputError) as info:
        resolve_controller(name, {})
    _one_line(info.value)
    assert info.value.field == "name" and words in info.value.message


def test_a_missing_reserved_module_does_not_break_the_others(monkeypatch):
    # reserved names are imported only when asked for
    monkeypatch.setitem(REGISTRY, "ghost", "concic.controllers.ghost_module_xyz:Ghost")
    with pytest.raises(InputError) as info:
        resolve_controller("ghost", {})
    assert "cannot import" in info.value.message
    assert type(resolve_controller("stanley", {})).__name__ == "StanleyController"


def test_layout_mismatch_is_refused_at_reset():
    ctrl = resolve_controller("nonlinear", {})
    with pytest.raises(InputError) as info:
        ctrl.reset(PRESETS["diffdrive"], make_path({"shape": "line", "length_m": 5.0}, "t"))
    assert info.value.field == "vehicle" and "diffdrive" in info.value.message
    dd = resolve_controller("diffdrive", {})
    with pytest.raises(InputError):
        dd.reset(PRESETS["concic3"], make_path({"shape": "line", "length_m": 5.0}, "t"))


def test_module_class_resolves_beside_the_scenario_file(tmp_path):
    """A scenario names ``module:Class`` of a file in its own folder; nothing on sys.path."""
    from concic.run.runner import run_scenario

    name = "concic_beside_scenario_ctrl"
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / f"{name}.py").write_text(textwrap.dedent(USER_MODULE))
    scenario = folder / "s.toml"
    scenario.write_text(
        textwrap.dedent(
            f"""\
            name = "beside"
            plant = "kinematic"
            [vehicle]
            preset = "concic3"
            [path]
            shape = "line"
            length_m = 20.0
            [speed]
            speed_mps = 1.0
            [initial]
            offset_m = 0.2
            [controller]
            name = "{name}:HoldLine"
            params = {{ k = 1.5 }}
            [simulation]
            duration_s = 8.0
            """
        )
    )
    try:
        result = run_scenario(scenario, record=False, figures=False)
        assert result.status == "completed"
        assert abs(result.offset_m[-1]) < 0.01  # the user's law drove the run
        assert str(folder) not in sys.path  # the folder was searched, not left on the path
    finally:
        sys.modules.pop(name, None)
    with pytest.raises(InputError, match="cannot import module"):
        resolve_controller(f"{name}:HoldLine", {"k": 1.5})  # not beside a scenario: not found
