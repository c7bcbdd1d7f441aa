"""Plants on the edges of the valid vehicle range (issue 10)."""

from __future__ import annotations

import numpy as np
import pytest

from concic.core.types import Pose2D, SteerCommand
from concic.plants import make_plant
from concic.vehicles import PRESETS


def test_mujoco_plant_without_steering_lag():
    """steer_lag_s = 0 is allowed; the plant compiled its home keyframe with two activations
    and refused ("keyframe 'home': invalid act size"). Without the lag filter the servo turns
    the unit as a stiff position servo: a 0.1 rad command is held within 1 % after 0.2 s."""
    v = PRESETS["concic3"].replace(steer_lag_s=0.0)
    plant = make_plant("mujoco", v, 0.001)
    plant.reset(Pose2D(0.0, 0.0, 0.0), 1.0)
    state = None
    for _ in range(20):
        state = plant.step(SteerCommand(front_steer_rad=0.1, speed_mps=1.0), 10)
    assert state.front_steer_rad == pytest.approx(0.1, rel=1e-2)
    assert np.isfinite(state.yaw_rate_radps) and state.yaw_rate_radps > 0.0
