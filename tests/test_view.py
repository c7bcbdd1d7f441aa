"""``concic view``: refusal without a display, the force arrows it draws, the nudge key."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_scenario import edited, write

from concic.cli import main
from concic.plants import make_plant
from concic.run.runner import simulate
from concic.run.scenario import scenario_from_mapping
from concic.run.viewer import ARROW_N_PER_M, NudgedPlant, tyre_force_arrows
from concic.vehicles import PRESETS


def test_view_without_a_display_refuses_in_one_line(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    path = write(tmp_path, edited(plant="mujoco"))
    assert main(["view", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert "DISPLAY" in err and "no display" in err


def test_the_force_arrows_are_the_tyres_lateral_forces() -> None:
    """Drawn at each contact, horizontal, across the wheel's rolling direction (the front
    unit's is yaw + its reported steer angle), 1 m per ARROW_N_PER_M, pointing left of the
    wheel for a positive force."""
    vehicle = PRESETS["concic3"]
    plant = make_plant("mujoco", vehicle, 0.001)
    from concic.core.types import Pose2D, SteerCommand

    plant.reset(Pose2D(0.0, 0.0, 0.4), 1.0)
    state = plant.step(SteerCommand(front_steer_rad=0.2, rear_steer_rad=-0.2, speed_mps=1.0), 600)
    arrows = tyre_force_arrows(plant, state)
    assert len(arrows) == len(state.wheel_names)
    front = state.wheel_names.index("front")
    start, end = arrows[front]
    vec = end - start
    assert vec[2] == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(vec) == pytest.approx(abs(state.lateral_force_n[front]) / ARROW_N_PER_M)
    heading = state.yaw_rad + state.front_steer_rad
    left = np.array([-math.sin(heading), math.cos(heading)])
    assert abs(state.lateral_force_n[front]) > 5.0  # a turning unit carries a side force
    cos = vec[:2] @ left / np.linalg.norm(vec[:2])
    assert cos == pytest.approx(math.copysign(1.0, state.lateral_force_n[front]), abs=2e-3)
    c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
    spec = next(w for w in vehicle.wheels() if w.name == "front")
    under = np.array([state.x_m + c * spec.x_m, state.y_m + s * spec.x_m])
    np.testing.assert_allclose(start[:2], under, atol=5e-3)  # at the unit's contact
    assert start[2] < 0.02


def test_a_nudge_pushes_the_vehicle_sideways() -> None:
    data = {
        "name": "nudge",
        "plant": "nonlinear3",
        "vehicle": {"preset": "concic3"},
        "path": {"shape": "line", "length_m": 20.0},
        "speed": {"speed_mps": 1.0},
        "controller": {"name": "nonlinear"},
        "simulation": {"duration_s": 1.0},
    }
    scenario = scenario_from_mapping(data, "nudge")
    runs = {}
    for direction in (0.0, 1.0, -1.0):
        plant = NudgedPlant(make_plant("nonlinear3", scenario.vehicle, 0.001))
        if direction:
            plant.nudge(direction, scenario.vehicle.weight_n)
        runs[direction] = simulate(scenario, plant=plant).offset_m
    assert np.max(np.abs(runs[0.0])) < 1e-9  # on the line, nothing moves it
    assert np.max(runs[1.0]) > 5e-3 and np.min(runs[-1.0]) < -5e-3  # left is +offset
    np.testing.assert_allclose(runs[1.0], -runs[-1.0], atol=1e-9)
