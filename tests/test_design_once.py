"""A run designs its controller's gain schedule once: a scenario's load checks that the
controller fits the vehicle (the LQR family's ``check_fit``) without designing, and still
refuses what the controller's reset would refuse."""

from __future__ import annotations

import pytest

from concic.controllers.lqr import LqrController
from concic.controllers.lqr_slow import SlowLqrController
from concic.core.errors import InputError
from concic.run.runner import run_scenario
from concic.run.scenario import scenario_from_mapping

POINTS = 7  # schedule_points: a run's one schedule is this many designs


def _scenario(controller: dict, preset: str = "concic3", plant: str = "kinematic"):
    return scenario_from_mapping(
        {
            "name": "design_once",
            "plant": plant,
            "vehicle": {"preset": preset},
            "path": {"shape": "circle", "radius_m": 3.0},
            "speed": {"speed_mps": 1.0},
            "controller": controller,
            "simulation": {"duration_s": 0.1},
        },
        "test_design_once",
    )


@pytest.fixture
def designs(monkeypatch) -> list[float]:
    """The speeds every LQR-family design is asked for (lqr, lqr_lag, lqr_double, lqr_slow;
    preview designs through lqr_slow's design_slow)."""
    asked: list[float] = []
    for cls, method in ((LqrController, "design"), (SlowLqrController, "design_slow")):
        original = getattr(cls, method)

        def counted(self, vehicle, speed_mps, _original=original):
            asked.append(speed_mps)
            return _original(self, vehicle, speed_mps)

        monkeypatch.setattr(cls, method, counted)
    return asked


@pytest.mark.parametrize("name", ["lqr", "lqr_lag", "lqr_double", "lqr_slow", "preview"])
def test_load_designs_nothing_and_the_run_designs_one_schedule(designs, name) -> None:
    params = {"schedule_points": POINTS}
    scenario = _scenario({"name": name, "params": params})
    assert designs == []
    run_scenario(scenario)
    assert len(designs) == POINTS
    assert len(set(designs)) == POINTS  # one design per grid speed, none twice


def test_a_wrapped_lqr_is_checked_without_designing(designs) -> None:
    steering = {"steering": "lqr", "steering_params": {"schedule_points": POINTS}}
    scenario = _scenario({"name": "speed_regulated", "params": steering})
    assert designs == []
    run_scenario(scenario)
    assert len(designs) == POINTS


@pytest.mark.parametrize(
    "controller",
    [
        {"name": "lqr"},
        {"name": "preview"},
        {"name": "speed_regulated", "params": {"steering": "lqr_slow"}},
    ],
    ids=["lqr", "preview", "speed_regulated_lqr_slow"],
)
def test_the_load_still_refuses_a_vehicle_the_controller_cannot_steer(designs, controller):
    with pytest.raises(InputError) as info:
        _scenario(controller, preset="diffdrive")
    assert info.value.field == "controller.name"
    assert "cannot drive this vehicle" in info.value.message
    assert designs == []


def test_double_steer_lqr_refuses_a_front_steered_vehicle_at_load(designs) -> None:
    with pytest.raises(InputError) as info:
        _scenario({"name": "lqr_double"}, preset="tricycle")
    assert "needs a double_steer" in info.value.message
